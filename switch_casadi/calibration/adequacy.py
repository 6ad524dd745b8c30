"""Does a fit explain the data within their noise? Per channel, the residuals against the noise
level known from the recording alone (``noise``).

A model that explains a channel leaves residuals that look like its noise: their root mean
square close to the noise level, and no structure in time. Two statistics per channel:

* ratio = rms(residual) / noise over the samples that are not outliers (an outlier: a residual
  beyond OUTLIER noise levels, 5.7e-7 of Gaussian samples, or OUTLIER robust deviations of the
  residuals themselves if they are wider: a misfit's residuals are not outliers of it; reported,
  left out of the rms);
  a fit explains the channel only if ratio <= RATIO_MAX. The noise level is itself estimated to
  a few per cent and a replay on a finite mesh is not exact, so a ratio a little above one is
  no misfit; a wrong model leaves a ratio of several.
* p_value: a whiteness test, the lag-one autocorrelation rho of the residuals (white noise:
  rho sqrt(n) is standard normal; two-sided): a misfit leaves residuals that change slowly, so
  neighbours agree. The channel fails below ALPHA. Values, not signs: a rounded channel's
  residuals take a few lattice values whose signs follow the model's distance to the nearest
  level, while their values are white once the noise is a third of the step or more (dither).
  Below that (the noise level at its floor, the resolution's q / sqrt(12)) the residual is the
  rounding's own slow sawtooth, and whiteness cannot be tested: p_value is None. Nor can it at
  the replay's accuracy (``estimate.replay_accuracy``), the floor of a noiseless recording's
  noise level: its residual is the integrators' own smooth error.

A channel with more than MAX_OUTLIER_SHARE outliers is not explained either: those are no
longer single bad samples.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .noise import MAD_TO_SD

OUTLIER = 5.0                 # |residual| / noise beyond which a sample is an outlier
RATIO_MAX = 1.2               # rms residual / noise above which the model does not explain the channel
ALPHA = 1e-3                  # whiteness p-value below which the residuals are not white
UNDITHERED = 1.2              # a noise level within this factor of the rounding floor q / sqrt(12): no test
MAX_OUTLIER_SHARE = 0.005     # more outliers than this share: not single bad samples


@dataclass(frozen=True)
class ChannelAdequacy:
    """How well one channel is explained: rms_residual and noise in the channel's unit."""

    rms_residual: float
    noise: float
    ratio: float
    p_value: float | None
    samples: int
    outliers: int
    outlier_times: list[float]      # the first 20, in time order

    @property
    def adequate(self) -> bool:
        return (self.ratio <= RATIO_MAX and (self.p_value is None or self.p_value >= ALPHA)
                and self.outliers <= MAX_OUTLIER_SHARE * max(self.samples, 1))

    def to_json(self) -> dict:
        return {**asdict(self), "adequate": self.adequate}


def whiteness(residual: np.ndarray) -> float:
    """Two-sided p-value of the residuals' lag-one autocorrelation under white noise (1.0 for
    fewer than three samples or constant residuals)."""
    r = residual - np.mean(residual) if len(residual) else residual
    power = float(r @ r)
    if len(r) < 3 or power == 0.0:
        return 1.0
    rho = float(r[1:] @ r[:-1]) / power
    return math.erfc(abs(rho) * math.sqrt(len(r)) / math.sqrt(2.0))


def channel_adequacy(residual: np.ndarray, noise: float, times: np.ndarray, resolution: float = 0.0,
                     floor: float = 0.0) -> ChannelAdequacy:
    """The adequacy statistics of one channel's residuals (model - data) at ``times``, its data
    rounded to ``resolution`` (0: not rounded), replayed to within ``floor`` (0: exactly)."""
    residual, times = np.asarray(residual, dtype=float), np.asarray(times, dtype=float)
    finite = residual[np.isfinite(residual)]
    spread = max(noise, MAD_TO_SD * float(np.median(np.abs(finite - np.median(finite))))) if len(finite) else noise
    bad = ~(np.abs(residual) <= OUTLIER * spread)       # NaN and inf count as outliers too
    kept = residual[~bad]
    rms = math.sqrt(float(np.mean(kept**2))) if len(kept) else math.inf
    dithered = noise > UNDITHERED * max(resolution / math.sqrt(12.0), floor)
    return ChannelAdequacy(rms, float(noise), rms / noise, whiteness(kept) if dithered else None, len(residual),
                           int(np.sum(bad)),
                           sorted(float(t) for t in times[bad])[:20])


def adequacy(residuals: dict[str, list[tuple[np.ndarray, np.ndarray]]], noise: dict[str, float],
             resolutions: dict[str, float] | None = None, floors: dict[str, float] | None = None
             ) -> dict[str, ChannelAdequacy]:
    """Per channel: its residuals over every recording ({channel: [(residual, times), ...]}), its
    resolution and the replay's accuracy (``channel_adequacy``)."""
    out = {}
    for name, parts in residuals.items():
        out[name] = channel_adequacy(np.concatenate([r for r, _ in parts]), noise[name],
                                     np.concatenate([t for _, t in parts]), (resolutions or {}).get(name, 0.0),
                                     (floors or {}).get(name, 0.0))
    return out


def verdict(channels: dict[str, ChannelAdequacy]) -> str:
    """One line: the channels the fit does not explain, with their ratio (empty if it explains all)."""
    bad = [(name, c) for name, c in channels.items() if not c.adequate]
    if not bad:
        return ""
    parts = []
    for name, c in bad:
        why = [f"rms residual {c.ratio:.3g} x its noise {c.noise:.3g}"]
        if c.p_value is not None and c.p_value < ALPHA:
            why.append(f"residuals not white (lag-one autocorrelation p = {c.p_value:.2g})")
        if c.outliers > MAX_OUTLIER_SHARE * c.samples:
            why.append(f"{c.outliers} outliers")
        parts.append(f"{name}: {', '.join(why)}")
    return "the model does not explain " + "; ".join(parts)
