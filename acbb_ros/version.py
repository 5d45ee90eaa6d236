"""The package version: the one source (``setup.py`` reads it; a test compares ``package.xml``)."""

__version__ = '0.2.0'
