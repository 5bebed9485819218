//! Finding the hairstyles of a collection: files, folders (recursively) and list files.

use std::path::{Path, PathBuf};

/// Extensions of strand files a folder walk picks up.
pub const STRAND_EXTENSIONS: [&str; 6] = ["data", "hair", "bin", "ply", "obj", "npz"];

/// One hairstyle to synthesise.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Input {
    /// Unique name: the path relative to the folder it was found under, without extension,
    /// separators replaced by `__` (a plain file's name is its stem).
    pub name: String,
    pub path: PathBuf,
}

/// Why the inputs could not be listed.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("input does not exist: {0}")]
    Missing(PathBuf),
    #[error("cannot read {what}: {cause}, in {path}")]
    Io { what: &'static str, cause: std::io::Error, path: PathBuf },
    #[error("two inputs have the same name {name:?}: {a} and {b}; give them distinct file names")]
    Duplicate { name: String, a: PathBuf, b: PathBuf },
}

fn is_strand_file(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| STRAND_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

fn name_of(rel: &Path) -> String {
    let stem = rel.with_extension("");
    stem.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect::<Vec<_>>().join("__")
}

fn walk(root: &Path, dir: &Path, out: &mut Vec<Input>) -> Result<(), InputError> {
    let rd =
        std::fs::read_dir(dir).map_err(|cause| InputError::Io { what: "a folder", cause, path: dir.to_path_buf() })?;
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(root, &p, out)?;
        } else if is_strand_file(&p) {
            let rel = p.strip_prefix(root).unwrap_or(&p);
            out.push(Input { name: name_of(rel), path: p.clone() });
        }
    }
    Ok(())
}

/// A list file: one path per line (relative to the list's folder), `#` comments.
fn is_list_file(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| matches!(e, "txt" | "lst" | "list"))
}

/// Expands the command-line inputs into hairstyles, sorted by name, names unique.
pub fn collect_inputs(args: &[PathBuf]) -> Result<Vec<Input>, InputError> {
    let mut out = Vec::new();
    for a in args {
        if a.is_dir() {
            walk(a, a, &mut out)?;
        } else if a.is_file() && is_list_file(a) {
            let text = std::fs::read_to_string(a).map_err(|cause| InputError::Io {
                what: "a list file",
                cause,
                path: a.clone(),
            })?;
            let base = a.parent().unwrap_or(Path::new("."));
            for line in text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')) {
                let p = base.join(line);
                if !p.exists() {
                    return Err(InputError::Missing(p));
                }
                let name = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                out.push(Input { name, path: p });
            }
        } else if a.is_file() {
            let name = a.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            out.push(Input { name, path: a.clone() });
        } else {
            return Err(InputError::Missing(a.clone()));
        }
    }
    out.sort();
    for w in out.windows(2) {
        if w[0].name == w[1].name {
            return Err(InputError::Duplicate { name: w[0].name.clone(), a: w[0].path.clone(), b: w[1].path.clone() });
        }
    }
    Ok(out)
}

/// A deterministic share of the inputs: shard `index` of `count` takes the inputs whose name
/// hashes to it. Stable when the collection grows (no reshuffling of the others).
pub fn shard(inputs: Vec<Input>, index: usize, count: usize) -> Vec<Input> {
    inputs
        .into_iter()
        .filter(|i| (hairtool_dataset::manifest::fnv1a(i.name.as_bytes()) % count as u64) as usize == index)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folders_lists_and_shards() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("a/b")).unwrap();
        for f in ["a/x.data", "a/b/x.hair", "a/readme.md", "y.ply"] {
            std::fs::write(d.path().join(f), b"").unwrap();
        }
        let found = collect_inputs(&[d.path().join("a")]).unwrap();
        let names: Vec<_> = found.iter().map(|i| i.name.as_str()).collect();
        assert_eq!(names, ["b__x", "x"]);
        std::fs::write(d.path().join("list.txt"), "# two\ny.ply\na/x.data\n").unwrap();
        let listed = collect_inputs(&[d.path().join("list.txt")]).unwrap();
        assert_eq!(listed.len(), 2);
        let all: Vec<Input> = (0..100).map(|i| Input { name: format!("h{i}"), path: PathBuf::new() }).collect();
        let shards: Vec<Vec<Input>> = (0..4).map(|k| shard(all.clone(), k, 4)).collect();
        assert_eq!(shards.iter().map(Vec::len).sum::<usize>(), 100);
        assert!(shards.iter().all(|s| s.len() > 10));
        assert!(collect_inputs(&[d.path().join("nope")]).is_err());
    }
}
