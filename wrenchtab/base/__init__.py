"""The bottom layer: what every other layer may use and that uses none of them.

``jit`` is the one jit policy of every Numba kernel, ``checks`` the argument validators behind
the error messages, ``progress`` the progress reporting of long work, ``version`` the library
version that table files and caches record.
"""
