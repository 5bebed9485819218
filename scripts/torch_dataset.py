#!/usr/bin/env python3
"""A PyTorch Dataset over a `hairtool synth` output folder that draws what `hairtool train` draws.

One item is one hairstyle of a split (the manifest's `split`), drawn as one training iteration
of `hairtool train` draws it (crates/doae/src/sampling.rs, docs/pytorch.md):

- `uniform_points` rows of `/uniform` and `salient_points` of `/salient`: one contiguous
  window of each at a random start, wrapping round the end (the clouds are stored in random
  order, so a window is a uniform sample without replacement); a cloud smaller than the draw is
  taken whole plus random repeats. Farthest point sampling then picks `tokens` of each drawn
  cloud, from a random drawn point (`random_fps_start`) or the first.
- `queries_per_iter` supervision queries in three windows (layout 4, docs/synth.md): with
  `even_sampling`, `even_fraction` of them spread evenly over the non-empty hair bins, a window
  of rounds of `/query/even` (one row of every non-empty hair bin per round; the remainder from
  one more round at bins picked at random); the rest drawn with replacement from a pool of
  `importance_pool` times as many — a window of the hair rows of `/query/rows` (interleaved so
  that it holds every bin in proportion) and one of the bust's, in proportion to their counts
  (`/query/bin_counts`) — with weight `exp(-|sdf| / sdf_tau_m) + importance_floor` (systematic
  resampling), computed from the window itself.

The settings are the `[sampling]` keys of a training configuration (configs/train*.toml) and
the model's `tokens`; `HairDataset.from_config` reads them from such a file. Draws are
deterministic per (seed, epoch, index) but are not the same random numbers as `hairtool train`
(whose streams are ChaCha8): the same distribution, checked against hairtool's own draws by
tests/torch_dataset_test.py. Arrays are read with h5py by dataset name (`/uniform`,
`/salient`, `/query/rows`, `/query/even`, `/query/bin`, `/query/bin_counts`), a window at a
time, never a whole tuple.

Only numpy and h5py are needed to draw; with torch installed the Dataset is a
`torch.utils.data.Dataset` whose items are tensors, for a `DataLoader`:

    from torch_dataset import HairDataset
    ds = HairDataset.from_config("datasets/synth", "configs/train-tiny.toml", split="train")
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, num_workers=2)
    for epoch in range(10):
        ds.set_epoch(epoch)          # new windows every epoch (workers re-read it per epoch
        for batch in loader:         # with persistent_workers=False, the default)
            uni, sal, tok_u, tok_s, q = peer_inputs(batch)   # doae_peer.Doae.encode/decode

usage: torch_dataset.py DATA [--config configs/train-tiny.toml] [--split train] [--index 0]
                        [--seed 0] [--epoch 0]   (prints one draw's shapes and bin counts)
"""
import argparse
import json
import math
import os
import tomllib

import h5py
import numpy as np

try:
    import torch
    from torch.utils.data import Dataset as _Base
except ImportError:  # drawing needs numpy and h5py only
    torch = None
    _Base = object

#: `SamplingConfig::default()` of crates/doae/src/config.rs.
SAMPLING_DEFAULTS = dict(
    uniform_points=4096,
    salient_points=2048,
    queries_per_iter=8192,
    even_sampling=True,
    even_fraction=0.5,
    sdf_tau_m=0.01,
    importance_floor=0.05,
    importance_pool=2.0,
    random_fps_start=True,
)

SPLITS = ("train", "val", "test")


def _read_config_file(path):
    with open(path, "rb") as f:
        if path.endswith(".json"):
            return json.load(f)
        return tomllib.load(f)


def load_train_config(path):
    """The `[sampling]` table (defaults filled in), the model's `tokens` and the `seed` of a
    training configuration (TOML or JSON; the model inline or a file relative to it)."""
    cfg = _read_config_file(path)
    model = cfg.get("model")
    if isinstance(model, str):
        model = _read_config_file(os.path.join(os.path.dirname(path), model))
    if not isinstance(model, dict) or "tokens" not in model:
        raise ValueError(f"no model configuration with `tokens`, in {path}")
    sampling = dict(SAMPLING_DEFAULTS)
    unknown = set(cfg.get("sampling", {})) - set(sampling)
    if unknown:
        raise ValueError(f"unknown [sampling] keys {sorted(unknown)}, in {path}")
    sampling.update(cfg.get("sampling", {}))
    return dict(sampling=sampling, tokens=int(model["tokens"]), seed=int(cfg.get("seed", 0)))


def farthest_point_sampling(points, k, start):
    """Indices of `k` points picked greedily by FPS from `start`, the lowest index among equal
    distances; a cloud of fewer than `k` points is cycled through again (crates/doae/src/fps.rs:
    the same f32 arithmetic, so the same indices)."""
    p = np.ascontiguousarray(points[:, :3], dtype=np.float32)
    n = len(p)
    if n == 0 or k == 0:
        return np.zeros(0, np.int64)
    nearest = np.full(n, np.inf, np.float32)
    selected = []
    current = start % n
    for _ in range(min(k, n)):
        selected.append(current)
        d = p - p[current]
        np.minimum(nearest, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2], out=nearest)
        current = int(np.argmax(nearest))
    out = np.array(selected, np.int64)
    return np.resize(out, k) if k > n else out


def apportion(total, sizes):
    """`total` split over `sizes` in proportion: largest remainders, ties to the lower index,
    never more than a size (`apportion` of sampling.rs)."""
    sizes = [int(s) for s in sizes]
    s = sum(sizes)
    if s == 0:
        return [0] * len(sizes)
    total = min(total, s)
    exact = [total * x / s for x in sizes]
    out = [math.floor(e) for e in exact]
    left = total - sum(out)
    for i in sorted(range(len(sizes)), key=lambda i: (-(exact[i] - math.floor(exact[i])), i)):
        if left == 0:
            break
        if out[i] < sizes[i]:
            out[i] += 1
            left -= 1
    return out


def _window(rng, n, k):
    """The spans `(start, length)` of a window of `k <= n` rows of `n` at a random start,
    wrapping round the end."""
    start = int(rng.integers(n))
    first = min(k, n - start)
    return [(start, first)] + ([(0, k - first)] if k > first else [])


def _rows(spans):
    return np.concatenate([np.arange(s, s + l, dtype=np.int64) for s, l in spans]) if spans else np.zeros(0, np.int64)


def _read(ds, spans):
    """Rows of the h5py dataset `ds` in the spans, one read per span."""
    parts = [ds[s : s + l] for s, l in spans if l > 0]
    return np.concatenate(parts) if parts else ds[0:0]


def _read_cloud(ds, k, rng, what):
    n = ds.shape[0]
    if n == 0:
        raise ValueError(f"the {what} cloud is empty")
    if k <= n:
        spans = _window(rng, n, k)
        return _read(ds, spans), _rows(spans)
    whole = ds[0:n]
    extra = rng.integers(n, size=k - n)
    return np.concatenate([whole, whole[extra]]), np.concatenate([np.arange(n), extra])


def _round_spans(start, rounds, table_rounds, width):
    """Spans of `rounds` rounds of `width` rows of a table of `table_rounds` rounds, from
    round `start`, cycling round the end."""
    spans, at, left = [], start, rounds
    while left > 0:
        r = min(left, table_rounds - at)
        spans.append((at * width, r * width))
        left -= r
        at = 0
    return spans


def draw_queries(f, sampling, rng, want_rows=False):
    """The supervision queries of one draw from the open tuple `f`, as a dict: `points`, `sdf`,
    `orientation`, `query_class`, `bins` (each query's orientation bin), `n_even`; with
    `want_rows` also `rows` (each query's row in the query arrays) and `even_rows` (the rows
    of `/query/even` the even part read). The even part comes first: whole rounds of the even
    table (one row of every non-empty hair bin each) and, for the remainder, one more round at
    bins picked at random; then the importance part, drawn by weight from a pool that is one
    window of the hair queries (which the layout interleaves so that a window holds every bin in
    proportion) and one of the bust's, in proportion to their counts."""
    counts = f["query/bin_counts"][:].astype(np.int64)
    if len(counts) < 2 or counts.sum() == 0:
        raise ValueError("the tuple has no supervision queries")
    bust = len(counts) - 1
    hair_rows, bust_rows = int(counts[:bust].sum()), int(counts[bust])
    filled = np.flatnonzero(counts[:bust] > 0)
    table = f["query/even"]
    width = len(filled)
    table_rounds = table.shape[0] // width if width else 0
    total = int(sampling["queries_per_iter"])
    parts, bins, classes = [], [], []
    even_rows = np.zeros(0, np.int64)
    if sampling["even_sampling"] and width and table_rounds:
        n_even = int(math.floor(total * float(np.float32(sampling["even_fraction"])) + 0.5))  # f32 in train
        per, extra = divmod(n_even, width)
        spans = _round_spans(int(rng.integers(table_rounds)), per + (extra > 0), table_rounds, width)
        read = _read(table, spans)
        picks = np.concatenate([np.arange(per * width), per * width + rng.choice(width, size=extra, replace=False)])
        even_rows = _rows(spans)[picks]
        parts.append(read[picks])
        bins.append(filled[picks % width])
        classes.append(np.ones(n_even, np.int64))
    n_even = sum(len(p) for p in parts)
    n_importance = total - n_even
    rows = [np.zeros(0, np.int64)]
    if n_importance > 0:
        pool_size = max(1, math.ceil(n_importance * float(np.float32(sampling["importance_pool"]))))
        share = apportion(pool_size, [hair_rows, bust_rows])
        pool, pool_rows, pool_class = [], [], []
        for c, base, n, k in ((1, 0, hair_rows, share[0]), (0, hair_rows, bust_rows, share[1])):
            if k > 0:
                spans = [(base + s, l) for s, l in _window(rng, n, k)]
                pool.append(_read(f["query/rows"], spans))
                pool_rows.append(_rows(spans))
                pool_class.append(np.full(k, c, np.int64))
        pool, pool_rows, pool_class = np.concatenate(pool), np.concatenate(pool_rows), np.concatenate(pool_class)
        d = pool[:, 6]
        tau, floor = np.float32(sampling["sdf_tau_m"]), np.float32(sampling["importance_floor"])
        finite = np.isfinite(d)
        w = np.where(finite, np.exp(-(np.abs(np.where(finite, d, 0)) / tau)) + floor, 0).astype(np.float32)
        cdf = np.cumsum(w.astype(np.float64))
        acc = cdf[-1]
        if not acc > 0:
            raise ValueError("no drawn query has a positive importance weight (non-finite sdf?)")
        # Systematic resampling, as hairtool: one offset, evenly spaced points of the CDF.
        u = (rng.random() + np.arange(n_importance)) / n_importance * acc
        k = np.minimum(np.searchsorted(cdf, u, side="right"), len(cdf) - 1)
        parts.append(pool[k])
        rows.append(pool_rows[k])
        classes.append(pool_class[k])
        # The bins of the pool's rows: the same windows of /query/bin.
        read = np.unique(pool_rows)
        pool_bins = np.concatenate([f["query/bin"][s : s + l] for s, l in _spans_of(read)])
        bins.append(pool_bins[np.searchsorted(read, pool_rows[k])])
    q = np.concatenate(parts).astype(np.float32, copy=False)
    out = dict(points=q[:, 0:3], orientation=q[:, 3:6], sdf=q[:, 6], query_class=np.concatenate(classes),
               bins=np.concatenate(bins).astype(np.int64), n_even=n_even)
    if want_rows:
        # Rank i of bin b is the i-th hair row of bin b (the layout keeps a bin's rank order).
        hair_bin = f["query/bin"][:hair_rows].astype(np.int64)
        order = np.argsort(hair_bin, kind="stable")
        first = np.concatenate([[0], np.cumsum(counts[:bust])])
        b = filled[even_rows % width] if width else np.zeros(0, np.int64)
        rank = (even_rows // max(width, 1)) % np.maximum(counts[b], 1)
        out["rows"] = np.concatenate([order[first[b] + rank]] + rows)
        out["even_rows"] = even_rows
    return out


def _spans_of(rows):
    """Runs of consecutive row numbers of sorted unique `rows` as spans (start, length)."""
    if len(rows) == 0:
        return []
    breaks = np.flatnonzero(np.diff(rows) != 1) + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [len(rows)]])
    return [(int(rows[s]), int(e - s)) for s, e in zip(starts, ends)]


class HairDataset(_Base):
    """The hairstyles of one split of a synth folder, each item one training draw (see the
    module docstring). Items are dicts of numpy arrays, or of torch tensors with torch
    installed (`as_torch`):

    | key | shape | dtype |
    |---|---|---|
    | `uniform`, `salient` | `[uniform_points, 7]`, `[salient_points, 7]` | float32 rows `[x, y, z, ox, oy, oz, c]` |
    | `uniform_tokens`, `salient_tokens` | `[tokens]` | int64 indices into the drawn cloud (FPS) |
    | `query_points`, `query_orientation` | `[queries_per_iter, 3]` | float32 |
    | `query_sdf` | `[queries_per_iter]` | float32, metres |
    | `query_class` | `[queries_per_iter]` | int64, 1 hair, 0 bust |
    | `index` | `[]` | int64; `name`: str |

    `return_rows=True` adds the row numbers read (`uniform_rows`, `salient_rows`; `query_rows`,
    each query's row in the query arrays; `even_rows`, the rows of `/query/even` the even part
    read), `query_bins` (each query's orientation bin) and `even_queries` (how many of the
    queries, first, are the even part), for tests.
    """

    def __init__(self, root, split="train", sampling=None, tokens=256, seed=0, as_torch=None, return_rows=False):
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r} ({', '.join(SPLITS)})")
        manifest = os.path.join(root, "manifest.json")
        with open(manifest) as f:
            entries = json.load(f)["entries"]
        self.root = root
        self.split = split
        self.entries = [e for e in entries if e["split"] == split]
        self.sampling = dict(SAMPLING_DEFAULTS, **(sampling or {}))
        self.tokens = int(tokens)
        self.seed = int(seed)
        self.epoch = 0
        self.as_torch = (torch is not None) if as_torch is None else bool(as_torch)
        if self.as_torch and torch is None:
            raise ImportError("as_torch=True needs torch")
        self.return_rows = return_rows

    @classmethod
    def from_config(cls, root, config_path, split="train", **kw):
        """A dataset with the `[sampling]`, `tokens` and `seed` of a training configuration."""
        c = load_train_config(config_path)
        kw.setdefault("seed", c["seed"])
        return cls(root, split, sampling=c["sampling"], tokens=c["tokens"], **kw)

    def set_epoch(self, epoch):
        """Draws of another epoch: new windows, queries and FPS starts for every hairstyle."""
        self.epoch = int(epoch)

    def __len__(self):
        return len(self.entries)

    def path(self, index):
        return os.path.join(self.root, self.entries[index]["file"])

    def draw(self, index, epoch=None):
        """The draw of hairstyle `index` (numpy), deterministic in (seed, epoch, index)."""
        if not 0 <= index < len(self.entries):
            raise IndexError(f"hairstyle index {index} out of range (the {self.split} split has {len(self)})")
        epoch = self.epoch if epoch is None else int(epoch)
        rng = np.random.default_rng([self.seed, epoch, index])
        s, path = self.sampling, self.path(index)
        try:
            with h5py.File(path, "r") as f:
                uniform, uniform_rows = _read_cloud(f["uniform"], int(s["uniform_points"]), rng, "uniform")
                uniform_tokens = self._fps(uniform, rng)
                salient, salient_rows = _read_cloud(f["salient"], int(s["salient_points"]), rng, "salient")
                salient_tokens = self._fps(salient, rng)
                q = draw_queries(f, s, rng, want_rows=self.return_rows)
        except (OSError, KeyError, ValueError) as e:
            raise type(e)(f"{e}, in {path}") from e
        out = dict(
            uniform=uniform.astype(np.float32, copy=False),
            uniform_tokens=uniform_tokens,
            salient=salient.astype(np.float32, copy=False),
            salient_tokens=salient_tokens,
            query_points=q["points"].astype(np.float32, copy=False),
            query_sdf=q["sdf"].astype(np.float32, copy=False),
            query_orientation=q["orientation"].astype(np.float32, copy=False),
            query_class=q["query_class"],
            index=np.int64(index),
        )
        if self.return_rows:
            out.update(uniform_rows=uniform_rows, salient_rows=salient_rows, query_rows=q["rows"],
                       even_rows=q["even_rows"], query_bins=q["bins"], even_queries=q["n_even"])
        out["name"] = self.entries[index]["name"]
        return out

    def _fps(self, rows, rng):
        start = int(rng.integers(len(rows))) if self.sampling["random_fps_start"] else 0
        return farthest_point_sampling(rows, self.tokens, start)

    def __getitem__(self, index):
        d = self.draw(int(index))
        if self.as_torch:
            d = {k: (torch.from_numpy(np.asarray(v)) if isinstance(v, (np.ndarray, np.generic)) else v) for k, v in d.items()}
        return d


def peer_inputs(batch):
    """`(uniform, salient, tokens_u, tokens_s, queries)` of a collated batch, the arguments of
    doae_peer.Doae.encode(uniform, salient, tok_u, tok_s) and .decode(z, queries)."""
    take = lambda rows, idx: rows[torch.arange(rows.shape[0])[:, None], idx]  # noqa: E731
    return (batch["uniform"], batch["salient"], take(batch["uniform"], batch["uniform_tokens"]),
            take(batch["salient"], batch["salient_tokens"]), batch["query_points"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data")
    ap.add_argument("--config", default="configs/train-tiny.toml")
    ap.add_argument("--split", default="train", choices=SPLITS)
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--epoch", type=int, default=0)
    a = ap.parse_args()
    kw = {} if a.seed is None else dict(seed=a.seed)
    ds = HairDataset.from_config(a.data, a.config, a.split, as_torch=False, return_rows=True, **kw)
    d = ds.draw(a.index, a.epoch)
    with h5py.File(ds.path(a.index), "r") as f:
        bins_total = len(f["query/bin_counts"])
    bins = d["query_bins"]
    print(json.dumps(dict(
        name=d["name"], hairstyles=len(ds), even_queries=d["even_queries"],
        shapes={k: [list(np.shape(v)), str(np.asarray(v).dtype)] for k, v in d.items() if k != "name"},
        queries_per_bin=np.bincount(bins, minlength=bins_total).tolist())))


if __name__ == "__main__":
    main()
