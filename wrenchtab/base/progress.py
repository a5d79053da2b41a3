"""Progress reporting of long work (table builds, field maps, verification, simulation).

One place decides how a bar looks and where it goes (standard error), so that every long job of
the library and the CLI reports the same way.
"""
import sys


def progress_bar(total, desc, unit, initial=0, delay=0.0, leave=True):
    """A tqdm bar on standard error (``update(n)``, ``close()``); ``total`` may be None (unknown).

    Parameters
    ----------
    total : int or None
        Units of work in all.
    desc, unit : str
        Label of the bar and name of one unit of work ("pose", "eval", "cycle").
    initial : int
        Units already done (a resumed build).
    delay : float
        Seconds before the bar first shows (short jobs stay silent).
    leave : bool
        Keep the finished bar on the terminal.
    """
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, unit_scale=True, dynamic_ncols=True,
                delay=delay, leave=leave, disable=None, file=sys.stderr, mininterval=1.0 if delay else 0.1)
