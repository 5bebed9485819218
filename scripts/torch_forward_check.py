#!/usr/bin/env python3
"""hairtool's forward pass against PyTorch's on the same weights and the same fixed input.

Exports CKPT with `hairtool export --safetensors`, loads the file into the PyTorch peer's model
(shared/peers/doae_peer.py) with `load_state_dict(strict=True)`, runs the encoder and the
decoder on the fixed input that `torch_interop forward CKPT` (crates/doae/examples) prints with
hairtool's outputs, and reports the largest absolute difference of every output, in float32
and in float64 (the model cast to double: how far hairtool's f32 is from exact), with the seconds of each
pass (PyTorch's second run; hairtool's one run, which includes its first-call costs).

The peer's classes are used unchanged when the configuration is one they can express (8
Fourier frequencies of base 1 on raw metres, MLP ratio 4, LayerNorm epsilon 1e-5, log-variance
clamp [-30, 20]: configs/model/doae-tiny.json). Otherwise the model is a port: the peer's
classes with the embedding, MLP widths, epsilons and clamp of the configuration (same module
names, so the same file loads), printed as `"model": "port"`.

Not part of CI (it needs torch). One JSON line on stdout.

usage: torch_forward_check.py CKPT [--hairtool target/release/hairtool]
           [--interop target/release/examples/torch_interop] [--peer ../shared/peers/doae_peer.py]
           [--uniform 2048 --salient 1024 --queries 4096] [--threads 2]
"""
import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch
import torch.nn as nn
from safetensors.torch import load_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_dataset import farthest_point_sampling  # noqa: E402

PEER_DEFAULTS = dict(fourier_frequencies=8, frequency_base=1.0, position_centre_m=[0.0, 0.0, 0.0],
                     position_half_extent_m=1.0, mlp_ratio=4, layer_norm_eps=1e-5, logvar_min=-30.0,
                     logvar_max=20.0)


def load_peer(path):
    spec = importlib.util.spec_from_file_location("doae_peer", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def build(peer, c):
    """The peer's Doae for configuration `c`, ported where the peer's classes hard-code a
    setting (returns the model and "peer" or "port")."""
    m = peer.Doae(c["width"], c["heads"], c["encoder_layers"], c["decoder_layers"], c["latent_channels"])
    if all(np.allclose(c[k], v) for k, v in PEER_DEFAULTS.items()):
        return m, "peer"

    class Embedding(nn.Module):
        """The peer's Fourier on u = (x - centre) / half_extent with frequencies base·2^k."""

        def __init__(self):
            super().__init__()
            n = c["fourier_frequencies"]
            self.register_buffer("freqs", torch.tensor([np.float32(c["frequency_base"]) * 2.0**k for k in range(n)],
                                                       dtype=torch.float32))
            self.centre = torch.tensor(c["position_centre_m"], dtype=torch.float32)
            self.half = float(np.float32(c["position_half_extent_m"]))

        def forward(self, x):
            u = (x - self.centre.to(x.dtype)) / self.half
            e = (u[..., None] * self.freqs).flatten(-2)
            return torch.cat([u, e.sin(), e.cos()], -1)

    w, r, eps = c["width"], c["mlp_ratio"], c["layer_norm_eps"]
    dims = 3 + 6 * c["fourier_frequencies"]
    m.emb = Embedding()
    m.proj_u, m.proj_s = nn.Linear(dims + 4, w), nn.Linear(dims + 4, w)
    for h in m.heads:
        h["qproj"] = nn.Linear(dims, w)
    for mod in m.modules():
        if isinstance(mod, nn.LayerNorm):
            mod.eps = eps
        if isinstance(mod, peer.Block):
            mod.mlp = nn.Sequential(nn.Linear(w, r * w), nn.GELU(), nn.Linear(r * w, w))
    lo, hi = c["logvar_min"], c["logvar_max"]

    def encode(uniform, salient, tok_u, tok_s):  # the peer's, with the configuration's clamp
        su, ss = m.embed(uniform, m.proj_u), m.embed(salient, m.proj_s)
        q = torch.cat([m.embed(tok_u, m.proj_u), m.embed(tok_s, m.proj_s)], 1)
        x = m.cross_u(q, su) + m.cross_s(q, ss)
        for b in m.enc:
            x = b(x)
        mean, logvar = m.pre_kl(m.ln(x)).chunk(2, -1)
        return mean, logvar.clamp(lo, hi)

    m.encode = encode
    return m, "port"


def run(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    shared = os.environ.get("SHARED", os.path.join(root, "..", "shared"))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--hairtool", default=os.path.join(root, "target/release/hairtool"))
    ap.add_argument("--interop", default=os.path.join(root, "target/release/examples/torch_interop"))
    ap.add_argument("--peer", default=os.path.join(shared, "peers/doae_peer.py"))
    ap.add_argument("--uniform", type=int, default=2048)
    ap.add_argument("--salient", type=int, default=1024)
    ap.add_argument("--queries", type=int, default=4096)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    with tempfile.TemporaryDirectory() as tmp:
        st = os.path.join(tmp, "model.safetensors")
        listing = run([a.hairtool, "export", "--safetensors", a.checkpoint, st, "--json"])
        state = load_file(st)
    ref = run([a.interop, "forward", a.checkpoint, "--uniform", str(a.uniform), "--salient", str(a.salient),
               "--queries", str(a.queries)])
    c = json.loads(listing["metadata"]["model_config"])
    peer = load_peer(a.peer)
    model, kind = build(peer, c)
    state.pop("mean_latent", None)
    model.load_state_dict(state, strict=True)
    model.eval()
    inp = ref["inputs"]
    uni = np.asarray(inp["uniform"], np.float32)
    sal = np.asarray(inp["salient"], np.float32)
    tu, ts = np.asarray(inp["uniform_tokens"]), np.asarray(inp["salient_tokens"])
    fps_same = bool(np.array_equal(farthest_point_sampling(uni, c["tokens"], 0), tu)
                    and np.array_equal(farthest_point_sampling(sal, c["tokens"], 0), ts))
    q = np.asarray(inp["queries"], np.float32)
    T, L = c["tokens"], c["latent_channels"]
    want = {k: np.asarray(v, np.float64) for k, v in ref["outputs"].items()}
    shapes = dict(mean=(1, 2 * T, L), logvar=(1, 2 * T, L), sdf=(1, len(q), 1), orientation=(1, len(q), 3),
                  class_logits=(1, len(q), 2))
    result = dict(model=kind, config=c, torch=torch.__version__, threads=a.threads, fps_indices_equal=fps_same,
                  points=dict(uniform=len(uni), salient=len(sal), queries=len(q)),
                  hairtool_seconds=ref["seconds"])
    for dtype in (torch.float32, torch.float64):
        m = model.to(dtype)
        t = lambda x: torch.from_numpy(x).to(dtype)[None]  # noqa: E731
        with torch.no_grad():
            for _ in range(2):  # the second run is timed
                t0 = time.perf_counter()
                mean, logvar = m.encode(t(uni), t(sal), t(uni[tu]), t(sal[ts]))
                t1 = time.perf_counter()
                sdf, ori, cls = m.decode(mean, t(q))
                t2 = time.perf_counter()
        got = dict(mean=mean, logvar=logvar, sdf=sdf, orientation=ori, class_logits=cls)
        diffs = {}
        for k, v in got.items():
            v = v.double().numpy()
            w = want[k].reshape(shapes[k])
            diffs[k] = dict(max_abs_diff=float(np.abs(v - w).max()), max_abs=float(np.abs(w).max()))
        name = "float32" if dtype == torch.float32 else "float64"
        result[name] = dict(diffs=diffs, seconds=dict(encode=t1 - t0, decode=t2 - t1))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
