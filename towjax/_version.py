"""The package version (one place: ``towjax.__version__`` and the files towjax writes)."""

__version__ = "0.1.0"
