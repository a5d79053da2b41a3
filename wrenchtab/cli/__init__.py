"""The ``wrenchtab`` command line: thin click commands over the library."""
