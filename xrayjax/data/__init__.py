"""Readers for GDXray (series layout, ground truth, the C0001 rig files)."""

from ._root import default_gdxray_root as default_gdxray_root
