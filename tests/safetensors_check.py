#!/usr/bin/env python3
"""`hairtool export --safetensors` read by Python's safetensors package (numpy only).

A small run is trained with `hairtool train` on the synthetic dataset of `torch_interop
fixture`, exported with `--json --mean-latent`, and the file is loaded with
`safetensors.numpy.load_file`; every tensor's name, shape and dtype must be the listing's and
the PyTorch peer's `state_dict` (enumerated here from shared/peers/doae_peer.py, or taken from
the peer's module itself when torch is installed), the metadata the listing's with the model
configuration, and every tensor's sum and sum of absolute values those of the checkpoint's
parameters (the listing takes them from the burn record, not from the file).

usage: safetensors_check.py --hairtool target/release/hairtool --interop target/release/examples/torch_interop
Prints one line per check and `safetensors: N passed, M failed, K skipped`; exits 1 on a failure.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.environ.get("SHARED", os.path.join(ROOT, "..", "shared"))

#: A small model with two blocks per stack (so `enc.1`, `heads.k.stack.1` exist) and the USC
#: box embedding (frequency base pi), trained for two iterations.
TRAIN_TOML = """
batch_size = 2
iterations = 2
seed = 3
val_every = 2
val_hairstyles = 1
checkpoint_every = 2
mean_latent_batch = 2
[model]
width = 32
heads = 4
encoder_layers = 2
decoder_layers = 2
latent_channels = 8
tokens = 32
frequency_base = 3.14159265
position_centre_m = [0.0, 1.5, 0.025]
position_half_extent_m = 0.5
[sampling]
uniform_points = 512
salient_points = 256
queries_per_iter = 1024
"""


def peer_state_dict(c):
    """Names and shapes of doae_peer.Doae(width, heads, enc_layers, dec_layers, latent)'s
    state_dict, in registration order, from its modules: emb (buffer freqs), proj_u, proj_s,
    cross_u, cross_s, enc, ln, pre_kl, post_kl, heads (stack, qproj, cross, out; outputs 1, 3, 2)."""
    w, lat, e = c["width"], c["latent_channels"], 3 + 6 * c["fourier_frequencies"]
    out = [("emb.freqs", [c["fourier_frequencies"]])]

    def linear(p, i, o, bias=True):
        out.append((p + ".weight", [o, i]))
        if bias:
            out.append((p + ".bias", [o]))

    def norm(p):
        out.extend([(p + ".weight", [w]), (p + ".bias", [w])])

    def block(p, cross):
        norm(p + ".ln1")
        if cross:
            norm(p + ".lnkv")
        out.append((p + ".attn.in_proj_weight", [3 * w, w]))
        linear(p + ".attn.out_proj", w, w, bias=False)
        norm(p + ".ln2")
        linear(p + ".mlp.0", w, 4 * w)
        linear(p + ".mlp.2", 4 * w, w)

    linear("proj_u", e + 4, w)
    linear("proj_s", e + 4, w)
    block("cross_u", True)
    block("cross_s", True)
    for i in range(c["encoder_layers"]):
        block(f"enc.{i}", False)
    norm("ln")
    linear("pre_kl", w, 2 * lat)
    linear("post_kl", lat, w)
    for k, o in enumerate((1, 3, 2)):
        for i in range(c["decoder_layers"]):
            block(f"heads.{k}.stack.{i}", False)
        linear(f"heads.{k}.qproj", e, w)
        block(f"heads.{k}.cross", True)
        norm(f"heads.{k}.out.0")
        linear(f"heads.{k}.out.1", w, o)
    return out


class Checks:
    def __init__(self):
        self.passed, self.failed, self.skipped = 0, 0, 0

    def check(self, name, ok, detail=""):
        if ok:
            self.passed += 1
            print(f"ok   {name}")
        else:
            self.failed += 1
            print(f"FAIL {name}: {detail}")

    def skip(self, name, why):
        self.skipped += 1
        print(f"skip {name}: {why}")


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-2000:]}")
    return p.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hairtool", default=os.path.join(ROOT, "target/release/hairtool"))
    ap.add_argument("--interop", default=os.path.join(ROOT, "target/release/examples/torch_interop"))
    a = ap.parse_args()
    c = Checks()
    with tempfile.TemporaryDirectory() as tmp:
        data, run_dir, out = os.path.join(tmp, "data"), os.path.join(tmp, "run"), os.path.join(tmp, "m.safetensors")
        cfg = os.path.join(tmp, "train.toml")
        with open(cfg, "w") as f:
            f.write(TRAIN_TOML)
        run([a.interop, "fixture", data])
        run([a.hairtool, "-q", "train", "--data", data, "--config", cfg, "--out", run_dir])
        listing = json.loads(run([a.hairtool, "export", "--safetensors", run_dir, out, "--json", "--mean-latent"]))
        tensors = load_file(out)
        with safe_open(out, framework="numpy") as f:
            metadata = f.metadata()

    listed = {t["name"]: t for t in listing["tensors"]}
    c.check("the file's names are the listing's", set(tensors) == set(listed),
            sorted(set(tensors) ^ set(listed)))
    bad = [n for n, t in listed.items() if n in tensors and list(tensors[n].shape) != t["shape"]]
    c.check("every shape is the listing's", not bad, bad)
    bad = [n for n, t in listed.items() if n in tensors and not (tensors[n].dtype == np.float32 and t["dtype"] == "F32")]
    c.check("every tensor is float32 (F32)", not bad, bad)
    c.check("the metadata is the listing's", metadata == listing["metadata"], (metadata, listing["metadata"]))
    config = json.loads(metadata.get("model_config", "{}"))
    c.check("the metadata holds the model configuration, names and format",
            config.get("width") == 32 and config.get("decoder_layers") == 2 and metadata.get("names") == "doae_peer/1"
            and metadata.get("format") == "pt", metadata)

    want = peer_state_dict(config)
    got = [(t["name"], t["shape"]) for t in listing["tensors"] if t["name"] != "mean_latent"]
    c.check("names and shapes are doae_peer.py's state_dict, in its order", got == want,
            [x for x in zip(got, want) if x[0] != x[1]][:3])
    try:
        import torch  # noqa: F401

        sys.path.insert(0, os.path.join(SHARED, "peers"))
        import doae_peer

        m = doae_peer.Doae(config["width"], config["heads"], config["encoder_layers"], config["decoder_layers"],
                           config["latent_channels"])
        sd = [(k, list(v.shape)) for k, v in m.state_dict().items()]
        c.check("names and shapes are those of the peer module itself", sd == want, (sd[:3], want[:3]))
    except ImportError:
        c.skip("names and shapes are those of the peer module itself", "torch is not installed (CI: numpy only)")

    bad = []
    for n, t in listed.items():
        v = tensors[n].astype(np.float64)
        scale = max(1.0, t["abs_sum"])
        if abs(v.sum() - t["sum"]) > 1e-9 * scale or abs(np.abs(v).sum() - t["abs_sum"]) > 1e-9 * scale:
            bad.append((n, float(v.sum()), t["sum"]))
    c.check("every tensor's values sum as the checkpoint's parameters", not bad, bad[:3])
    freqs = np.float32(config["frequency_base"]) * 2.0 ** np.arange(config["fourier_frequencies"])
    c.check("emb.freqs is frequency_base * 2^k", np.array_equal(tensors["emb.freqs"], freqs.astype(np.float32)),
            tensors["emb.freqs"])
    c.check("the mean latent is [1, 2T, latent]",
            list(tensors["mean_latent"].shape) == [1, 2 * config["tokens"], config["latent_channels"]],
            tensors["mean_latent"].shape)
    n_params = sum(v.size for k, v in tensors.items() if k not in ("emb.freqs", "mean_latent"))
    c.check("the parameter count is the listing's", n_params == listing["parameters"], (n_params, listing["parameters"]))
    print(f"safetensors: {c.passed} passed, {c.failed} failed, {c.skipped} skipped")
    sys.exit(1 if c.failed else 0)


if __name__ == "__main__":
    main()
