"""The numba kernels compile for the argument types the project gives them."""

from localisation.jit import warm_up


def test_every_kernel_compiles_for_the_project_types():
    kernels = warm_up()
    # those called from Python (their callees compile into them)
    callees = {
        "spherefit._cholesky_solve",
        "spherefit._extension",
        "ellipsoidfit._weighted_rows",
        "ellipsoidfit._dot",
    }
    callees |= {"ellipsoidfit._positive_definite"}
    names = {k.split(":")[0] for k in kernels} - {f"localisation.{c}" for c in callees}
    assert names == {
        "localisation.spherefit._fit",
        "localisation.ellipsoidfit._fit",
        "localisation.surface.kernels.colour_mask",
        "localisation.surface.kernels.gated_depth",
        "localisation.surface.kernels.cloud",
    }
