#!/usr/bin/env bash
# Lists the crates whose features differ between `cargo build --release` (the binary's
# dependencies) and `cargo test --release --workspace` (every crate with its dev-dependencies).
# Each one listed is compiled twice on a fresh machine; switch the missing features on in the
# root Cargo.toml (see the comment there). Prints nothing and exits 0 when they agree.
set -euo pipefail
cd "$(dirname "$0")/.."
tree() { cargo tree --locked "$@" -f "{p} {f}" --prefix none | sed 's/ (\*)//' | sort -u; }
diff <(tree -e normal,build) <(tree --workspace -e normal,build,dev | grep -Ff <(tree -e normal,build | cut -d' ' -f1-2)) && echo "features agree"
