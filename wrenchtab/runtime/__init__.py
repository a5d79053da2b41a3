"""The runtime layer: what runs in the controller's cycle.

A loaded ``Table`` and its ``Decoupling`` (``table``), the packed form the kernels read
(``packed_table``), current allocation under limits (``allocation``) and yaw unwrapping
(``yaw_unwrap``); the allocation-free Numba pipeline is in ``kernels`` (``layout`` describes its
buffers, shared with the C export). It uses the table and physics layers.
"""
from wrenchtab.runtime.table import DEFAULT_TABLE_ENV, Decoupling, Table, decouple, default_table_path, load


__all__ = ["Table", "Decoupling", "load", "decouple", "default_table_path", "DEFAULT_TABLE_ENV"]
