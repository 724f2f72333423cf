"""xrayjax: active-vision threat detection in X-ray images, in JAX.

After Riffo, Flores & Mery, "Threat Objects Detection in X-ray Images Using an Active
Vision Approach", J Nondestruct Eval 36:44 (2017).
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("xrayjax")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
