"""xrayjax: active-vision threat detection in X-ray images, in JAX.

After Riffo, Flores & Mery, "Threat Objects Detection in X-ray Images Using an Active
Vision Approach", J Nondestruct Eval 36:44 (2017).
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("xrayjax")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

# The packages whose versions can change xrayjax's numbers (SIFT, resampling, k-means and
# voting arithmetic, segmentation, attenuation tables).
_RESULT_PACKAGES = (
    "xrayjax",
    "jax",
    "jaxlib",
    "numpy",
    "opencv-python-headless",
    "scikit-image",
    "xraylib",
)


def package_versions() -> dict[str, str | None]:
    """The installed versions of the packages that xrayjax's results depend on (`None` for
    one that is not installed), for the record of a run: the same code can give slightly
    different detections under other versions."""
    out: dict[str, str | None] = {}
    for name in _RESULT_PACKAGES:
        try:
            out[name] = _version(name)
        except PackageNotFoundError:
            out[name] = None
    return out
