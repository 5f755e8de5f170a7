"""Planar RGB-D alignment and its verification (numpy, with numba kernels for the inner loops).

Public API::

    from cvo_ros.align import align, AlignOptions, Prior, build_pyramid, align_pyramids

    result = align(prev_depth, curr_depth, intrinsics, init=(0.25, 0.0, 0.0),
                   prior=Prior.from_sigma(mean, sigma))
    result.delta, result.covariance, result.inlier_fraction, result.converged
    handheld = align(prev_depth, curr_depth, intrinsics, init=(0.0, 0.0, 0.0), free_tilt=True)
    handheld.delta, handheld.tilt        # planar marginals; the relative (dz, roll, pitch)

    from cvo_ros.align.photometric import photo_frame, refine_translation
    pose, moved = refine_translation(photo_frame(prev_rgb, prev_depth, intrinsics),
                                     photo_frame(curr_rgb, curr_depth, intrinsics), result.pose)
"""

from .planar import Alignment, AlignOptions, Prior, align, align_pyramids, frame_costs, warm_up
from .pyramid import LEVEL_FROM_OPTICAL, Level, Pyramid, build_pyramid
from .verify import Verdict, VerifyOptions, mahalanobis2, verify

__all__ = ["LEVEL_FROM_OPTICAL", "AlignOptions", "Alignment", "Level", "Prior", "Pyramid", "Verdict", "VerifyOptions", "align", "align_pyramids",
           "build_pyramid", "frame_costs", "mahalanobis2", "verify", "warm_up"]
