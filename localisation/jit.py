"""Compile the numba kernels (``spherefit``, ``ellipsoidfit``, ``surface_pixels``) into their
on-disk cache.

Compiling them takes a few seconds, once per install; loading them from the cache a fraction
of one. ``make install`` runs ``python -m localisation.jit`` so that the first perception
cycle of the service, a test or a benchmark does not compile them instead.
"""

from __future__ import annotations

import logging
import time

import numpy as np

log = logging.getLogger(__name__)


def warm_up() -> list[str]:
    """Run every kernel once with the argument types the project gives it; the kernels and
    their compiled signatures."""
    from localisation import ellipsoidfit, spherefit
    from localisation.surface import kernels as surface_pixels
    from localisation.surface.points import fruit_colour_mask, surface_point
    from localisation.types import Detection, Intrinsics

    t0 = time.perf_counter()
    K = Intrinsics(fx=600.0, fy=600.0, cx=320.0, cy=240.0, width=640, height=480)
    depth = np.full((480, 640), 0.5, dtype=np.float32)
    color = np.full((480, 640, 3), 90, dtype=np.uint8)
    color[200:280, 280:360] = (230, 120, 20)  # an orange square: the colour gate applies
    boxes = ((280, 200, 360, 280), (60, 60, 140, 140), (0, 200, 640, 280))
    # gated (a new depth array), ungated (a view of the image), and a box as wide as the
    # image, whose rows are contiguous (numba compiles each memory layout apart)
    for det in (Detection(b, 0.9, 0, "orange") for b in boxes):
        for image in (color, None):
            surface_point(det, depth, K, np.eye(4), color=image)
    fruit_colour_mask(color[:2])
    pts = np.random.default_rng(0).normal(size=(200, 3))
    pts = 0.035 * pts / np.linalg.norm(pts, axis=1, keepdims=True)
    spherefit.fit_sphere(pts, np.full(3, 0.01), 0.035)
    spherefit.fit_sphere(pts, np.full(3, 0.01), 0.035, radius_bounds=(0.01, 0.1))
    ellipsoidfit.fit_ellipsoid(pts, np.full(3, 0.001), 0.035, 0.035, np.full(6, 0.2), 0.002)
    kernels = [
        f"{mod.__name__}.{name}: {len(k.signatures)} signature(s)"
        for mod in (spherefit, ellipsoidfit, surface_pixels)
        for name, k in vars(mod).items()
        # the inlined helpers have no signatures of their own; one imported from another of
        # these modules is listed there
        if getattr(k, "signatures", None) and k.py_func.__module__ == mod.__name__
    ]
    log.info("numba kernels ready in %.1f s: %s", time.perf_counter() - t0, "; ".join(kernels))
    return kernels


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    warm_up()
