"""Verification: does the alignment agree with the frames and with an independent estimate?

An alignment is accepted when it converged, enough of frame k agrees with frame k-1 at the
solution (``inlier_fraction``), the data observe every direction (not ``degenerate``), and it
lies within the reference's uncertainty: the squared Mahalanobis distance
``(delta - reference)^T Sigma_ref^-1 (delta - reference)`` is at most ``gate`` (a chi-square
quantile with 3 degrees of freedom; components the reference knows nothing about, with an
infinite sigma, do not count).

Beyond the gate, an alignment is still accepted when the frames refute the reference: at the
solution its truncated cost (``planar.frame_costs``) is at most ``refute_ratio`` of the cost at
the reference, and at least ``refute_min_inlier_fraction`` of frame k agrees. A forward step
into a wall moves the robot a few centimetres where the network and the action's mean say 0.25
m; the alignment finds the stop, and a gate centred on either start would throw it away. On
the shipped bags every alignment the gate rejected was such a pair, and right within a few
millimetres. A corrupted alignment explains the frames worse than the reference, not better:
it stays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .planar import Alignment

CHI2_3DOF_999 = 16.27   # P(chi^2_3 <= 16.27) = 0.999


@dataclass(frozen=True)
class VerifyOptions:
    min_inlier_fraction: float = 0.2
    gate: float = CHI2_3DOF_999
    reject_degenerate: bool = True
    refute_ratio: float = 0.5               # cost at the solution / cost at the reference, at most
    refute_min_inlier_fraction: float = 0.5
    # Squared Mahalanobis distance (under the network's error) within which the network agrees
    # with a verified alignment from the action's expected motion: that alignment is published
    # without a second one from the network's estimate (see ``Estimator.refine``).
    agreement: float = 4.0


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    mahalanobis2: float     # squared distance to the reference (0 when the reference is uninformative)
    reason: str = ""        # why it was rejected ("" when accepted)
    refuted: bool = False   # accepted beyond the gate: the frames refute the reference


def mahalanobis2(delta, reference, sigma) -> float:
    """Squared Mahalanobis distance of ``delta`` from ``reference`` under independent ``sigma`` (3,)."""
    d = np.asarray(delta, np.float64) - np.asarray(reference, np.float64)
    sigma = np.asarray(sigma, np.float64)
    known = np.isfinite(sigma) & (sigma > 0)
    return float(np.sum((d[known] / sigma[known]) ** 2))


def verify(alignment: Alignment, reference, reference_sigma, *, costs: tuple[float, float] | None = None,
           options: VerifyOptions = VerifyOptions()) -> Verdict:
    """Accept or reject ``alignment`` against ``reference`` (3,) with per-component ``reference_sigma``;
    ``costs``: the frames' truncated costs at the solution and at the reference (without them the
    gate has the last word)."""
    m2 = mahalanobis2(alignment.delta, reference, reference_sigma)
    if not np.all(np.isfinite(alignment.delta)):
        return Verdict(False, m2, "not finite")
    if not alignment.converged:
        return Verdict(False, m2, alignment.reason or "not converged")
    if options.reject_degenerate and alignment.degenerate:
        return Verdict(False, m2, "degenerate geometry")
    if alignment.inlier_fraction < options.min_inlier_fraction:
        return Verdict(False, m2, f"inlier fraction {alignment.inlier_fraction:.2f} < {options.min_inlier_fraction}")
    if m2 > options.gate:
        if (costs is not None and costs[0] <= options.refute_ratio * costs[1]
                and alignment.inlier_fraction >= options.refute_min_inlier_fraction):
            return Verdict(True, m2, refuted=True)
        return Verdict(False, m2, f"Mahalanobis distance^2 {m2:.1f} > {options.gate}")
    return Verdict(True, m2)
