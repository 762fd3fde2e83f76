"""The package version (one place: the package namespace and `jaxwalk --version`
read it)."""

__version__ = "0.1.0"
