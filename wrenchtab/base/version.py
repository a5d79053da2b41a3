"""The library version: recorded in table files and cache keys, checked against Dask workers."""
__version__ = "0.1.0"
