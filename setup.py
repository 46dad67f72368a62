"""Builds the fit's compiled kernel (mvpose/fit/ckernel.pyx, Cython) when the package is installed;
everything else is in pyproject.toml. The extension is optional: where it cannot be built (no C
compiler), the package installs without it and the fit runs its plain-numpy path (slower, the
same results; ``mvpose.fit.kernel.AVAILABLE`` says which)."""
from setuptools import Extension, setup

try:
    from Cython.Build import cythonize
except ImportError:  # no Cython in the build environment: the numpy path only
    ext_modules = []
else:
    ext_modules = cythonize(
        [Extension("mvpose.fit.ckernel", ["mvpose/fit/ckernel.pyx"], optional=True,
                   # the same floating-point arithmetic as the numpy reference: no fused multiply-adds
                   extra_compile_args=["-O2", "-ffp-contract=off"])],
        compiler_directives={"language_level": "3"}, quiet=True)

setup(ext_modules=ext_modules)
