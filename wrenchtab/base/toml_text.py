"""TOML text from plain data (the standard library reads TOML but does not write it).

Enough of TOML for wrenchtab's own descriptions: strings, booleans, integers, floats (written
with ``repr``, so they read back bit for bit), lists of them (nested), tables and arrays of
tables. ``None`` values are left out (TOML has no null).
"""
import math


def value(v):
    """One TOML value: a string, bool, int, float or (nested) list of them."""
    if hasattr(v, "item") and hasattr(v, "dtype"):  # a numpy scalar
        v = v.item()
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(value(x) for x in v) + "]"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return repr(v)
    return str(v)


def _is_table_array(v):
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def table_lines(name, table):
    """``[name]`` with its plain entries, then its sub-tables (``[name.key]``) and arrays of tables
    (``[[name.key]]``)."""
    lines = ["", f"[{name}]"] if name else []
    nested = []
    for k, v in table.items():
        if isinstance(v, dict) or _is_table_array(v):
            nested.append((k, v))
        elif v is not None:
            lines.append(f"{k} = {value(v)}")
    for k, v in nested:
        full = f"{name}.{k}" if name else k
        if isinstance(v, dict):
            lines += table_lines(full, v)
        else:
            for item in v:
                sub = table_lines(full, item)
                sub[1] = f"[[{full}]]"
                lines += sub
    return lines


def dumps(d, header_lines=()):
    """``d`` (a dict) as TOML text, with ``header_lines`` as comments on top."""
    lines = [f"# {h}" if h else "#" for h in header_lines]
    lines += table_lines("", d)
    return "\n".join(lines) + "\n"
