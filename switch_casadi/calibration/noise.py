"""Measurement noise of a recorded channel, from the recording alone (never from a fit's residuals).

A smooth signal sampled densely has small differences of order k (y^(k) dt^k), white noise of
standard deviation sigma has k-th differences of variance C(2k, k) sigma^2. The noise level is
the root mean square of the k-th differences over evenly spaced valid samples, trimmed to those
within TRIM robust standard deviations (1.4826 times their median absolute deviation) of their
median and scaled by 1 / sqrt(C(2k, k)), for k = 1 .. MAX_ORDER, and the smallest of them: the
order at which the signal's own variation has dropped below the noise. The trimming drops
outliers and the few samples of a fast transient (switch-on, cut-off); a trimmed mean square,
unlike the MAD itself, stays right on rounded data, whose differences take a few values only.

A logger rounds to a step q (its resolution); rounding adds an error uniform on [-q/2, q/2], of
standard deviation q / sqrt(12), which the differences of a noisy signal carry (Sheppard) and
which is the floor of the noise level (a quantised signal whose noise is below its step has
mostly zero differences, but is not exact).
"""

from __future__ import annotations

import math

import numpy as np

MAX_ORDER = 4
TRIM = 5.0                        # differences beyond this many robust deviations are outliers
MAD_TO_SD = 1.482602218505602     # 1 / Phi^-1(3/4): the MAD of a normal variable is 0.6745 sigma
ON_GRID = 0.02                    # a sample within this share of a step of the grid lies on it
MIN_LEVELS = 8                    # a rounded channel uses at least this many levels
GRID_SHARE = 0.99                 # the share of samples that must lie on a grid for it to be the resolution
EVEN = 1e-6                       # sample intervals equal to within this share of the median are even


def resolution(y: np.ndarray) -> float:
    """The step q a channel is rounded to (0.0 if its values lie on no grid): the smallest gap
    between its distinct values, if at least MIN_LEVELS levels are used, GRID_SHARE of the samples
    are multiples of it from the median sample, and the samples repeat levels (a rounded channel
    has far fewer distinct values than samples). A noiseless channel of a few levels (a switched
    supply) is not rounded: its steps are its signal."""
    y = np.asarray(y, dtype=float)
    y = np.sort(y[np.isfinite(y)])
    values = np.unique(y)
    if len(values) < MIN_LEVELS or len(values) > len(y) / 2:
        return 0.0
    low, high = np.percentile(y, [1, 99])                       # a span no outlier sets
    scale = max(float(high - low), float(np.median(np.abs(y))))
    gaps = np.diff(values)
    gaps = gaps[gaps > 1e-9 * scale]
    if len(gaps) == 0:
        return 0.0
    q = float(np.min(gaps))
    units = (y - y[len(y) // 2]) / q
    on_grid = np.abs(units - np.round(units)) <= ON_GRID
    return q if np.mean(on_grid) >= GRID_SHARE and q <= scale / MIN_LEVELS else 0.0


def difference_noise(t: np.ndarray, y: np.ndarray, order: int, step: float = 0.0) -> float:
    """The noise standard deviation from the k-th differences (k = order) of evenly spaced valid
    samples: their root mean square within TRIM robust deviations (the MAD, at least the
    resolution ``step``) of their median (nan if fewer than 8 such differences)."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if len(y) < order + 8:
        return math.nan
    dt = np.diff(t)
    even = np.abs(dt - np.median(dt)) <= EVEN * np.median(dt)
    d = np.diff(y, order)
    # a difference counts only if every interval it spans is even
    window = np.convolve(~even, np.ones(order), mode="valid") == 0
    d = d[window]
    if len(d) < 8:
        return math.nan
    centred = d - np.median(d)
    spread = max(MAD_TO_SD * float(np.median(np.abs(centred))), step)
    kept = centred[np.abs(centred) <= TRIM * spread]
    return math.sqrt(float(np.mean(kept**2)) / math.comb(2 * order, order)) if spread > 0 else 0.0


def noise_level(t: np.ndarray, y: np.ndarray) -> float:
    """The channel's noise standard deviation: the smallest difference estimate over the orders
    1 .. MAX_ORDER, at least the rounding error q / sqrt(12) of its resolution (0.0 for a channel
    without noise or with too few samples)."""
    q = resolution(y)
    estimates = [s for s in (difference_noise(t, y, k, q) for k in range(1, MAX_ORDER + 1)) if not math.isnan(s)]
    return max(min(estimates, default=0.0), q / math.sqrt(12.0))

