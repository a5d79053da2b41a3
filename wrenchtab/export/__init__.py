"""Export for a real-time controller: the binary table image, the generated C headers and the C
decoupler (``c_export``; the C sources are in ``csrc/``)."""
from wrenchtab.export.c_export import check_export, export_c, write_binary


__all__ = ["export_c", "check_export", "write_binary"]
