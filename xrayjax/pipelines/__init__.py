"""Assemblies of the packages for one experiment, configured by recipes."""
