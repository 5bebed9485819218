#!/usr/bin/env python3
"""scripts/torch_dataset.py against the tuples and the draws of hairtool itself.

The dataset is `torch_interop fixture` (written by hairtool's own tuple writer, so in the
current layout): skewed orientation bins, an empty bin range, a bin smaller than its even
share, a salient cloud smaller than the draw. Checked: shapes and dtypes; every window within
its array (a wrapped contiguous run of rows; the even part whole rounds of the even table, hair
and bust rows where the layout puts them); the drawn values are the file's rows (the even
table's rows are the queries' own); each bin's even share; determinism per (seed, epoch, index); FPS against a
brute-force oracle and against hairtool's FPS on the same rows (the same indices); and the
draw statistics against those of `hairtool train`'s draws (`torch_interop draws`: per-bin
counts, even part per bin, hair share of the uniform window, near-surface share and mean
|sdf| of the importance part, bust share, FPS coverage), with even sampling and without.
The torch part (items as tensors, a DataLoader batch) runs only where torch is installed and is
reported as skipped elsewhere (CI has numpy and h5py only).

usage: torch_dataset_test.py [--interop target/release/examples/torch_interop]
Prints one line per test and `torch_dataset: N passed, M failed, K skipped`; exits 1 on a failure.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import traceback

import h5py
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import torch_dataset as td  # noqa: E402

TRAIN_TOML = """
batch_size = 2
iterations = 1
seed = {seed}
checkpoint_every = 1
[model]
width = 16
heads = 2
encoder_layers = 1
decoder_layers = 1
latent_channels = 4
tokens = 32
[sampling]
uniform_points = 512
salient_points = 256
queries_per_iter = 1000
even_sampling = {even}
even_fraction = 0.5
sdf_tau_m = 0.01
importance_floor = 0.05
"""
DRAWS = 300


class Skip(Exception):
    pass


def wrapped_run(rows, n):
    """Whether `rows` are consecutive modulo `n` (one window, wrapping round the end)."""
    return bool(np.all((rows - rows[0]) % n == np.arange(len(rows))))


class Suite:
    def __init__(self, interop, tmp):
        self.interop = interop
        self.data = os.path.join(tmp, "data")
        subprocess.run([interop, "fixture", self.data], check=True, capture_output=True)
        self.configs = {}
        for even in (True, False):
            path = os.path.join(tmp, f"train-{even}.toml")
            with open(path, "w") as f:
                f.write(TRAIN_TOML.format(seed=11, even=str(even).lower()))
            self.configs[even] = path
        self.ds = td.HairDataset.from_config(self.data, self.configs[True], as_torch=False, return_rows=True)
        self._rust = {}

    def rust(self, even):
        if even not in self._rust:
            out = subprocess.run([self.interop, "draws", self.data, self.configs[even], "--draws", str(DRAWS)],
                                 check=True, capture_output=True, text=True).stdout
            self._rust[even] = json.loads(out)
        return self._rust[even]

    def file(self, i):
        with h5py.File(self.ds.path(i), "r") as f:
            d = {k: f[k][:] for k in ("uniform", "salient", "query/points", "query/sdf", "query/orientation",
                                      "query/bin", "query/bin_counts", "query/even")}
        d["offsets"] = np.concatenate([[0], np.cumsum(d["query/bin_counts"].astype(np.int64))])
        return d

    # --- the tests -------------------------------------------------------------------------

    def test_splits_come_from_the_manifest(self):
        names = [td.HairDataset(self.data, s).entries for s in td.SPLITS]
        assert [len(n) for n in names] == [4, 1, 1], [len(n) for n in names]
        assert [e["name"] for e in names[0]] == ["fx0", "fx1", "fx2", "fx3"]
        assert len(self.ds) == 4

    def test_shapes_and_dtypes(self):
        s, t = self.ds.sampling, self.ds.tokens
        want = dict(uniform=((s["uniform_points"], 7), np.float32), salient=((s["salient_points"], 7), np.float32),
                    uniform_tokens=((t,), np.int64), salient_tokens=((t,), np.int64),
                    query_points=((s["queries_per_iter"], 3), np.float32), query_sdf=((s["queries_per_iter"],), np.float32),
                    query_orientation=((s["queries_per_iter"], 3), np.float32),
                    query_class=((s["queries_per_iter"],), np.int64))
        for i in range(len(self.ds)):
            d = self.ds.draw(i)
            for k, (shape, dtype) in want.items():
                assert d[k].shape == shape and d[k].dtype == dtype, (i, k, d[k].shape, d[k].dtype)
            assert d["uniform_tokens"].max() < s["uniform_points"] and d["salient_tokens"].max() < s["salient_points"]
            assert set(np.unique(d["query_class"])) <= {0, 1}

    def test_windows_are_within_their_arrays(self):
        for i in range(len(self.ds)):
            f = self.file(i)
            o = f["offsets"]
            bust = len(o) - 2
            filled = np.flatnonzero(np.diff(o)[:bust] > 0)
            table = len(f["query/even"])
            for epoch in range(5):
                d = self.ds.draw(i, epoch)
                n_u, n_s = len(f["uniform"]), len(f["salient"])
                assert wrapped_run(d["uniform_rows"], n_u), (i, epoch)
                if n_s >= len(d["salient_rows"]):
                    assert wrapped_run(d["salient_rows"], n_s), (i, epoch)
                else:  # the whole cloud once, then repeats
                    assert np.array_equal(d["salient_rows"][:n_s], np.arange(n_s)), (i, epoch)
                    assert d["salient_rows"].max() < n_s
                rows, e, bins = d["query_rows"], d["even_queries"], d["query_bins"]
                assert rows.min() >= 0 and rows.max() < o[-1]
                # The class is the bin's (hair bins below the bust's), and the file agrees.
                assert np.array_equal(d["query_class"], (bins < bust).astype(np.int64))
                assert np.array_equal(f["query/bin"][rows], bins)
                # Hair rows come first in the file, the bust's after.
                assert ((rows < o[bust]) == (bins < bust)).all()
                # The even part: whole rounds of the table from a wrapped start (one row of
                # every non-empty hair bin each), then single rows of the next round.
                t = d["even_rows"]
                w = len(filled)
                per = e // w
                assert t[0] % w == 0 and wrapped_run(t[: per * w], table), (i, epoch)
                assert np.array_equal(bins[:e], filled[t % w])
                if e > per * w:
                    nxt = (t[per * w - 1] + 1) % table
                    assert ((t[per * w :] >= nxt) & (t[per * w :] < nxt + w)).all()

    def test_values_are_the_files_rows(self):
        for i in (0, 3):
            f, d = self.file(i), self.ds.draw(i, 2)
            assert np.array_equal(d["uniform"], f["uniform"][d["uniform_rows"]])
            assert np.array_equal(d["salient"], f["salient"][d["salient_rows"]])
            r = d["query_rows"]
            assert np.array_equal(d["query_points"], f["query/points"][r])
            assert np.array_equal(d["query_sdf"], f["query/sdf"][r])
            assert np.array_equal(d["query_orientation"], f["query/orientation"][r])

    def test_even_sampling_gives_each_non_empty_hair_bin_its_share(self):
        for i in range(len(self.ds)):
            o = self.file(i)["offsets"]
            sizes = np.diff(o)
            hair = [b for b in range(len(sizes) - 1) if sizes[b] > 0]
            n_even = round(self.ds.sampling["queries_per_iter"] * self.ds.sampling["even_fraction"])
            for epoch in range(10):
                d = self.ds.draw(i, epoch)
                assert d["even_queries"] == n_even
                counts = np.bincount(d["query_bins"][:n_even], minlength=len(sizes))
                per = n_even // len(hair)
                assert all(counts[b] in (per, per + 1) for b in hair), counts
                assert counts[[b for b in range(len(sizes)) if b not in hair]].sum() == 0, counts
                assert counts.sum() == n_even
        # The rare bin (3 queries, fewer than its share) is drawn with repeats.
        assert self.file(0)["query/bin_counts"][1] == 3

    def test_draws_are_deterministic_per_seed_epoch_and_index(self):
        a, b = self.ds.draw(1, 4), self.ds.draw(1, 4)
        assert all(np.array_equal(a[k], b[k]) for k in a if k != "name")
        c = self.ds.draw(1, 5)
        assert not np.array_equal(a["uniform_rows"], c["uniform_rows"])
        other = td.HairDataset.from_config(self.data, self.configs[True], seed=12, as_torch=False, return_rows=True)
        assert not np.array_equal(a["query_rows"], other.draw(1, 4)["query_rows"])

    def test_fps_matches_the_brute_force_oracle(self):
        rng = np.random.default_rng(3)
        for n, k in ((300, 20), (64, 64), (5, 12)):
            p = rng.random((n, 3)).astype(np.float32)
            start = int(rng.integers(n))
            got = td.farthest_point_sampling(p, k, start)
            sel = [start]
            while len(sel) < min(k, n):
                d = ((p[:, None, :] - p[None, sel, :]) ** 2).sum(-1).min(1)
                sel.append(int(np.argmax(d)))
            want = np.resize(np.array(sel), k)
            assert np.array_equal(got, want), (n, k)

    def test_fps_matches_hairtools_on_the_same_rows(self):
        for h in self.rust(True)["hairstyles"]:
            first = h["first_draw"]
            for cloud in ("uniform", "salient"):
                rows = np.asarray(first[cloud], np.float32)
                tokens = np.asarray(first[cloud + "_tokens"])
                assert np.array_equal(td.farthest_point_sampling(rows, len(tokens), int(tokens[0])), tokens), h["name"]

    def agreement(self, even):
        rust = self.rust(even)
        ds = td.HairDataset.from_config(self.data, self.configs[even], as_torch=False, return_rows=True)
        assert rust["even_queries"] == (500 if even else 0)
        bad = []
        for i, h in enumerate(rust["hairstyles"]):
            assert h["name"] == ds.entries[i]["name"]
            o = np.asarray(h["bin_offsets"], np.int64)
            blocks, n_even = len(o) - 1, rust["even_queries"]
            stats = {}
            for epoch in range(DRAWS):
                d = ds.draw(i, epoch)
                bins = d["query_bins"]
                x = dict(uniform_hair_share=float((d["uniform"][:, 6] > 0.5).mean()),
                         uniform_token_cover_m=cover(d["uniform"], d["uniform_tokens"]),
                         salient_token_cover_m=cover(d["salient"], d["salient_tokens"]),
                         bust_share=float((d["query_class"] == 0).mean()))
                imp = d["query_sdf"][n_even:]
                x["importance_near_share"] = float((np.abs(imp) < ds.sampling["sdf_tau_m"]).mean())
                x["importance_abs_sdf_m"] = float(np.abs(imp.astype(np.float64)).mean())
                for b, cnt in enumerate(np.bincount(bins, minlength=blocks)):
                    x[f"bin_{b:02}"] = float(cnt)
                for b, cnt in enumerate(np.bincount(bins[:n_even], minlength=blocks)):
                    x[f"even_bin_{b:02}"] = float(cnt)
                for k, v in x.items():
                    stats.setdefault(k, []).append(v)
            assert set(stats) == set(h["stats"]), set(stats) ^ set(h["stats"])
            for k, vs in stats.items():
                r = h["stats"][k]
                se = np.sqrt((np.var(vs, ddof=1) + r["var"]) / DRAWS)
                if abs(np.mean(vs) - r["mean"]) > 5 * se + 1e-9:
                    bad.append((h["name"], k, float(np.mean(vs)), r["mean"], float(se)))
        assert not bad, bad

    def test_draw_statistics_agree_with_hairtool_train_even_sampling(self):
        self.agreement(True)

    def test_draw_statistics_agree_with_hairtool_train_without_even_sampling(self):
        self.agreement(False)

    def test_repository_configs_load(self):
        c = td.load_train_config(os.path.join(ROOT, "configs/train-tiny.toml"))
        assert c["tokens"] == 256 and c["sampling"]["queries_per_iter"] == 8192 and c["sampling"]["even_sampling"]
        c = td.load_train_config(os.path.join(ROOT, "configs/train-bench-no-even.toml"))
        assert c["tokens"] == 128 and c["sampling"]["even_sampling"] is False

    def test_torch_items_and_a_dataloader_batch(self):
        if td.torch is None:
            raise Skip("torch is not installed (CI: numpy and h5py only)")
        torch = td.torch
        ds = td.HairDataset.from_config(self.data, self.configs[True])
        item = ds[0]
        assert isinstance(item["uniform"], torch.Tensor) and item["uniform"].dtype == torch.float32
        batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2, num_workers=0)))
        uni, sal, tu, ts, q = td.peer_inputs(batch)
        assert tuple(uni.shape) == (2, 512, 7) and tuple(tu.shape) == (2, 32, 7) and tuple(q.shape) == (2, 1000, 3)
        assert torch.equal(tu[1], batch["uniform"][1][batch["uniform_tokens"][1]])
        assert batch["name"] == ["fx0", "fx1"]


def cover(rows, tokens):
    """Mean distance from each drawn point to its nearest token (as torch_interop computes it)."""
    p = rows[:, :3].astype(np.float64)
    d = np.sqrt(((p[:, None, :] - p[None, tokens, :]) ** 2).sum(-1)).min(1)
    return float(d.mean())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--interop", default=os.path.join(ROOT, "target/release/examples/torch_interop"))
    a = ap.parse_args()
    passed = failed = skipped = 0
    with tempfile.TemporaryDirectory() as tmp:
        suite = Suite(a.interop, tmp)
        for name in [n for n in dir(Suite) if n.startswith("test_")]:
            try:
                getattr(suite, name)()
                passed += 1
                print(f"ok   {name}")
            except Skip as e:
                skipped += 1
                print(f"skip {name}: {e}")
            except Exception:
                failed += 1
                print(f"FAIL {name}\n{traceback.format_exc()}")
    print(f"torch_dataset: {passed} passed, {failed} failed, {skipped} skipped")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
