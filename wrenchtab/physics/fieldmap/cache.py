"""The field-map disk cache: one file per mover, settings and coil height, keyed by a hash of
them, written atomically under a lock, checked on load (a damaged or foreign file is rebuilt)."""
import datetime
import hashlib
import io
import json

import numpy as np

from wrenchtab.base.files import atomic_write, exclusive_lock
from wrenchtab.base.jit import cache_root
from wrenchtab.base.version import __version__, code_digest
from wrenchtab.physics.fieldmap.build import build_map_set
from wrenchtab.physics.fieldmap.lattice import mover_layout
from wrenchtab.physics.fieldmap.plan import plan_maps


FORMAT = "wrenchtab-fieldmap"
FORMAT_VERSION = 3


def cache_dir():
    """Where field maps are cached: ``fieldmaps/`` in wrenchtab's cache folder (``$WRENCHTAB_CACHE``, else
    ``$XDG_CACHE_HOME/wrenchtab``, else ``~/.cache/wrenchtab``)."""
    return cache_root() / "fieldmaps"


def map_identity(mover, settings, coil_height):
    """The content the cache key is a hash of: the magnets, the settings, the coil height, the format,
    and the code that builds maps (the library version and a digest of the physics layer's sources),
    so that maps built by other code are rebuilt, not reused."""
    maps = {k: v for k, v in settings.describe().items() if k not in _RULE_FIELDS}
    return {"format": FORMAT, "format_version": FORMAT_VERSION,
            "magnets": [m.describe() for m in mover.magnets], "settings": maps, "coil_height_m": coil_height,
            "wrenchtab_version": __version__, "code": code_digest("base", "physics")}


_RULE_FIELDS = ("column_spacing_m", "bottom_column_spacing_m", "tilt_column_spacing_m")  # not in the maps


def map_key(identity):
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


_SETS = ("top", "bottom", "m1top", "m23top", "m1bottom", "m23bottom")
_PARTS = ("data", "ilev", "flev", "par")


def _digest(maps):
    h = hashlib.sha256()
    for name in _SETS:
        for part, arr in zip(_PARTS, maps[name]):
            h.update(name.encode() + part.encode())
            h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _save(path, maps, meta):
    arrays = {f"{n}_{p}": a for n in _SETS for p, a in zip(_PARTS, maps[n])}
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
    atomic_write(path, buf.getvalue())


def _load(path, key):
    """The cached maps at ``path`` if they are complete, ours and intact, else (None, reason)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
                return None, "written by another format version"
            if meta.get("key") != key:
                return None, "built for another mover or other settings"
            maps = {n: tuple(z[f"{n}_{p}"] for p in _PARTS) for n in _SETS}
    except (OSError, ValueError, KeyError, EOFError, json.JSONDecodeError) as exc:
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    except Exception as exc:  # zipfile.BadZipFile and friends: a damaged file
        return None, f"damaged ({type(exc).__name__})"
    if _digest(maps) != meta.get("sha256"):
        return None, "its checksum does not match (damaged)"
    maps["meta"] = meta
    return maps, None


_LOADED = {}


def cache_path(mover, settings, coil_height):
    """Path of the cache file of ``mover``'s maps (it may not exist yet)."""
    return cache_dir() / f"{map_key(map_identity(mover, settings, coil_height))[:24]}.npz"


def load_or_build(mover, settings, coil_height, progress=True, log=None):
    """The map set of ``mover`` for ``settings`` and coils of height ``coil_height`` (m): from this
    process, from the disk cache, or built (and cached). Returns a dict of map-set tuples and ``meta``."""
    identity = map_identity(mover, settings, coil_height)
    key = map_key(identity)
    if key in _LOADED:
        return _LOADED[key]
    path = cache_path(mover, settings, coil_height)
    with exclusive_lock(path.with_name(path.name + ".lock")):
        maps, why = (None, "not built yet") if not path.exists() else _load(path, key)
        if maps is None:
            if log is not None and path.exists():
                log(f"field map cache {path} is {why}; rebuilding it")
            layout = mover_layout(mover)
            plan = plan_maps(layout, settings, coil_height)
            built = build_map_set(layout, settings, plan, progress, f"field map of {mover.name}")
            meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "key": key, "identity": identity,
                    "plan": plan.describe(), "symmetry": layout.symmetry, "lattice_pitch_m": layout.pitch,
                    "zb_m": layout.zb, "footprint_m": layout.footprint.tolist(),
                    "build_seconds": built["seconds"],
                    "created": datetime.datetime.now(datetime.timezone.utc).astimezone().isoformat(timespec="seconds")}
            maps = {n: built[n] for n in _SETS}
            meta["sha256"] = _digest(maps)
            meta["bytes"] = int(sum(a.nbytes for n in _SETS for a in maps[n]))
            try:
                _save(path, maps, meta)
                meta["path"] = str(path)
            except OSError as exc:  # a read-only cache still gives a working model
                if log is not None:
                    log(f"could not write the field map cache {path}: {exc}")
            maps["meta"] = meta
        else:
            maps["meta"]["path"] = str(path)
    maps["meta"]["cache_path"] = str(path)
    _LOADED[key] = maps
    return maps


def forget_loaded():
    """Drop the maps held in this process (the disk cache stays)."""
    _LOADED.clear()


