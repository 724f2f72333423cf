"""`xrayjax info`: version, JAX backend, float64 and the GDXray root."""

import argparse
import os

NAME = "info"
HELP = "print the version, the JAX backend, whether float64 is on and the GDXray root"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--gdxray", default=None, help="GDXray root (default: $XRAYJAX_GDXRAY or ~/GDXray)"
    )


def run(args: argparse.Namespace) -> int:
    import jax

    from xrayjax import __version__
    from xrayjax.data import default_gdxray_root

    root = default_gdxray_root(args.gdxray)
    found = root.is_dir()
    print(f"xrayjax {__version__}")
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, devices {len(jax.devices())}")
    print(
        f"float64: {'on' if jax.config.jax_enable_x64 else 'off'} (JAX_ENABLE_X64={os.environ.get('JAX_ENABLE_X64', '')!r})"
    )
    if found:
        print(f"GDXray: found at {root}")
    else:
        print(
            f"GDXray: not found at {root}; set XRAYJAX_GDXRAY to use real images (the digital twin is used otherwise)"
        )
    return 0
