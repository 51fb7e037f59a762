"""Distance bins, bootstrap intervals and the "range where detection drops below 0.5"."""

from __future__ import annotations

import math

import numpy as np

from rangebench.errors import field_error

# The paper's widened tail after the 10 m bins: 100-120, 120-150, 150-200, then open.
TAIL_EDGES_M = (120.0, 150.0, 200.0)
MAX_BINS = 1000  # to 100 m, or in an edge list: '0.0001m' would make a million bins (9 GB, no end)


def parse_bins(spec: str) -> np.ndarray:
    """Bin edges in metres from ``--bins``.

    ``"10m"``: 10 m bins to 100 m, then 100-120, 120-150, 150-200 and an open last bin
    (edges end in ``inf``). ``"5m"``: the same with 5 m steps. ``"0,25,50,100,200"``:
    exactly these edges (add ``inf`` for an open last bin). Returns (k + 1,) increasing.
    """
    text = str(spec).strip().lower().replace(" ", "")
    try:
        if text.endswith("m") and "," not in text:
            step = float(text[:-1])
            if not 0 < step <= 100:
                raise ValueError
            if 100.0 / step > MAX_BINS:
                raise field_error("bins", f"{spec!r} makes {math.ceil(100.0 / step)} bins to 100 m, more than "
                                          f"{MAX_BINS}; use a step of at least {100.0 / MAX_BINS:g} m")
            edges = list(np.arange(0.0, 100.0 + 1e-9, step))
            if not math.isclose(edges[-1], 100.0):
                edges.append(100.0)
            edges += list(TAIL_EDGES_M) + [math.inf]
        else:
            edges = [math.inf if v in ("inf", "+inf") else float(v) for v in text.split(",") if v]
    except ValueError:
        raise field_error("bins", f"expected '10m' or comma-separated edges such as 0,25,50,100,200; "
                                  f"got {spec!r}") from None
    e = np.asarray(edges, float)
    if "," in text and len(e) - 1 > MAX_BINS:
        raise field_error("bins", f"{len(e) - 1} bins is more than {MAX_BINS}; use wider bins "
                                  f"(e.g. '1m' or '10m'), got {str(spec)[:40]!r}...")
    if len(e) < 2 or not np.all(np.diff(e) > 0) or e[0] < 0 or np.isnan(e).any():
        raise field_error("bins", f"edges must be at least two increasing non-negative numbers; got {spec!r}")
    return e


def bin_label(lo_m: float, hi_m: float) -> str:
    """``"0-10"``, ``"150-200"``, ``"200+"``."""
    f = lambda v: f"{v:g}"
    return f"{f(lo_m)}+" if math.isinf(hi_m) else f"{f(lo_m)}-{f(hi_m)}"


def assign_bins(distance_m, edges: np.ndarray) -> np.ndarray:
    """Bin index of each distance (n,); -1 outside ``[edges[0], edges[-1])`` or NaN."""
    d = np.asarray(distance_m, float)
    idx = np.searchsorted(edges, d, side="right") - 1
    ok = np.isfinite(d) & (d >= edges[0]) & (d < edges[-1])
    return np.where(ok, idx, -1)


def bootstrap_means(values, rng: np.random.Generator, n_boot: int = 1000) -> np.ndarray:
    """Means of ``n_boot`` resamples (with replacement) of the finite ``values``:
    (n_boot,). Empty -> all NaN; one value -> that value (a zero-width interval)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return np.full(n_boot, np.nan)
    idx = rng.integers(0, len(v), size=(n_boot, len(v)))
    return v[idx].mean(axis=1)


def interval(boot: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Percentile interval of bootstrap replicates (NaN when there are none)."""
    b = np.asarray(boot, float)
    b = b[np.isfinite(b)]
    if not len(b):
        return (math.nan, math.nan)
    a = (1 - level) / 2 * 100
    lo, hi = np.percentile(b, [a, 100 - a])
    return (float(lo), float(hi))


def first_crossing(x_m, rate, threshold: float = 0.5, lower_edge_m: float | None = None) -> float:
    """Distance where ``rate`` (k,) over increasing bin positions ``x_m`` (k,) first drops
    below ``threshold``: linear interpolation between the last bin at or above it and
    the first bin below it. Bins with NaN rate are skipped. If the first populated bin is
    already below, that is ``lower_edge_m`` (or its position); NaN if it never drops."""
    x = np.asarray(x_m, float)
    r = np.asarray(rate, float)
    ok = np.isfinite(x) & np.isfinite(r)
    x, r = x[ok], r[ok]
    for i in range(len(r)):
        if r[i] < threshold:
            if i == 0:
                return float(lower_edge_m if lower_edge_m is not None else x[0])
            x0, x1, r0, r1 = x[i - 1], x[i], r[i - 1], r[i]
            return float(x0 + (r0 - threshold) / (r0 - r1) * (x1 - x0))
    return math.nan
