"""Parallel, resumable, deterministic table builds.

The grid's poses, in flat C order, are cut into chunks of ``chunk_size``. Each chunk is an
independent job (Numba threads within it, joblib workers across chunks; the same jobs run on a
Dask cluster through joblib's backend). A finished chunk is written atomically as its own file
in ``<out>.parts/`` the moment it arrives, so an interrupted build (Ctrl-C, kill, power loss)
loses at most the chunks in flight and ``resume=True`` recomputes only those. When every chunk
is there the table file is assembled in order into ``<out>.tmp`` and renamed to ``<out>``: a
file at the output path is always complete. Every pose's K depends only on that pose, so the
file is the same bit for bit whatever the chunking, job count or backend.
"""
from dataclasses import dataclass
import json
import os
from pathlib import Path
import shutil
import time

import numpy as np

from wrenchtab.base.files import Locked, atomic_write, exclusive_lock
from wrenchtab.base.progress import reporter
from wrenchtab.base.version import __version__, code_digest
from wrenchtab.errors import TableError
from wrenchtab.physics.contact import coil_cuts_magnets
from wrenchtab.physics.wrench_model import WrenchModel, describe

from .coil_frame import coil_face_gaps as _face_gaps, coil_frame_wrenches, coil_reach_error
from .grid_symmetry import mirror_K
from .spec import find_shipped_spec, load_spec
from .tablefile import describe_file, write_table


DEFAULT_CHUNK = 256
BACKENDS = ("processes", "threads", "dask")


@dataclass
class ChunkJob:
    """Everything a worker needs, self-contained (no files): picklable for processes and Dask."""

    key: str
    mover: object
    stator: object
    model: object
    spec: object
    chunk_size: int
    threads: int
    serial: bool


_MODELS = {}


def compute_chunk(job, k):
    """K (poses, 6, n_coils) of chunk ``k``; runs in a worker."""
    import numba
    wm = _model_of(job.spec)
    s = k * job.chunk_size
    e = min(job.spec.n_computed, s + job.chunk_size)
    poses = job.spec.computed_poses(s, e)
    if not job.serial:
        numba.set_num_threads(max(1, min(job.threads, numba.config.NUMBA_NUM_THREADS)))
    if job.spec.kind == "coil":
        return k, coil_frame_wrenches(wm, poses, serial=job.serial)
    coils = job.spec.local_coil_centers()[None]
    return k, wm.compute(poses, coils, serial=job.serial)


def coil_face_gaps(spec, nodes):
    """``coil_frame.coil_face_gaps`` for the mover and coil of ``spec``."""
    return _face_gaps(spec.mover, spec.stator.coil, nodes)


def resolve_spec(mover=None, spec=None, dtype=None):
    if (mover is None) == (spec is None):
        raise TableError("give exactly one of --mover NAME (a shipped spec) or --spec FILE")
    return load_spec(find_shipped_spec(mover) if spec is None else spec, dtype)


def default_out(spec):
    return Path("tables") / f"{spec.name}.h5"


class _Parts:
    """The chunk files of an unfinished build: ``<out>.parts/{build.json, chunk_NNNNNN.npy}``."""

    def __init__(self, out):
        self.dir = Path(str(out) + ".parts")

    def chunk_path(self, k):
        return self.dir / f"chunk_{k:06d}.npy"

    def identity(self, spec, chunk_size, field_map=None):
        return {"spec": spec.canonical(), "description": describe_identity(spec), "chunk_size": chunk_size,
                "n_poses": spec.n_poses, "n_computed": spec.n_computed,
                "layout": "computed nodes (yaw period, x-y mirror), flat C order",
                "wrenchtab_version": __version__, "code": code_digest("base", "physics", "tables"),
                "field_map": field_map}

    def start(self, ident):
        self.dir.mkdir(parents=True, exist_ok=True)
        atomic_write(self.dir / "build.json", json.dumps(ident, sort_keys=True).encode())

    def read_identity(self):
        try:
            return json.loads((self.dir / "build.json").read_text())
        except (OSError, ValueError):
            return None

    def done(self, n_chunks, expected_rows):
        """Indices of chunks whose files are present and whole; damaged ones are removed."""
        done = set()
        for k in range(n_chunks):
            p = self.chunk_path(k)
            if not p.exists():
                continue
            try:
                a = np.load(p, mmap_mode="r")
                ok = a.dtype == np.float64 and a.shape == expected_rows(k)
            except (OSError, ValueError):
                ok = False
            if ok:
                done.add(k)
            else:
                p.unlink()
        return done

    def write(self, k, K):
        import io
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(K, dtype=np.float64))
        atomic_write(self.chunk_path(k), buf.getvalue())

    def read(self, k):
        return np.load(self.chunk_path(k))

    def remove(self):
        shutil.rmtree(self.dir, ignore_errors=True)



def describe_identity(spec):
    d = describe(spec.mover, spec.stator, spec.model)
    d["stator"]["array_size"] = spec.stator.array_size
    return d


def _check_writable(out):
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = parent / f".wrenchtab-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise TableError(f"cannot write the table to {str(out)!r}: {exc.strerror or exc}; choose "
                         "another --out") from None


def build(spec, out=None, jobs=1, backend="processes", scheduler=None, resume=False, force=False,
          chunk_size=None, threads=None, progress=True, log=None):
    """Build the table of ``spec`` (a TableSpec) into ``out``; returns a summary dict.

    Parameters
    ----------
    jobs : int
        Parallel workers across chunks (joblib). ``1`` runs in this process.
    backend : {"processes", "threads", "dask"}
        joblib backend for ``jobs > 1``. ``"dask"`` uses a ``dask.distributed`` cluster:
        ``scheduler`` is its address, or None for a local cluster of ``jobs`` workers.
    threads : int, optional
        Numba threads per worker (default: the machine's cores divided by ``jobs``).
    resume, force : bool
        Continue an interrupted build / start over, replacing what exists.
    progress : bool or callable
        True (default): progress on standard error (a bar on a terminal, a line per 10 % in a log);
        False: silent; a callable: ``progress(done_poses, total_poses)`` as chunks finish
        (``wrenchtab.base.progress.reporter``).
    """
    t0 = time.perf_counter()
    log = log or (lambda msg: None)
    out = Path(out) if out is not None else default_out(spec)
    if backend not in BACKENDS:
        raise TableError(f"backend = {backend!r}; expected one of {list(BACKENDS)}")
    if not (isinstance(jobs, int) and jobs >= 1):
        raise TableError(f"jobs = {jobs!r}; expected an integer >= 1")
    if scheduler is not None and backend != "dask":
        raise TableError("--scheduler only applies to --backend dask")
    if resume and force:
        raise TableError("give at most one of --resume and --force")
    _check_writable(out)
    lock = Path(str(out) + ".lock")
    try:
        with exclusive_lock(lock, wait=False):
            res = _build_locked(spec, out, jobs, backend, scheduler, resume, force, chunk_size, threads, progress,
                                log, t0)
            lock.unlink(missing_ok=True)  # done: the next build of this output starts unhindered
            return res
    except Locked as exc:
        raise TableError(f"another build of {str(out)!r} is running ({exc.holder}); wait for it to finish, "
                         "or build into another --out") from None


def _model_of(spec):
    key = spec.digest()
    wm = _MODELS.get(key)
    if wm is None:
        wm = _MODELS[key] = WrenchModel(spec.mover, spec.stator, spec.model)
    return wm


def field_map_identity(wm):
    """What a table records of the field maps it was built from (None for the direct model)."""
    if wm.field_map is None:
        return None
    m = wm.field_map.meta
    return {"sha256": m["sha256"], "key": m["key"]}


def check_reach(spec, wm, block=1 << 16):
    """Refuse, before any work, a coil-table spec with nodes the field model does not reach."""
    if spec.kind != "coil" or wm.min_coil_depth is None:
        return
    for s in range(0, spec.n_poses, block):
        why = coil_reach_error(wm, spec.poses(s, min(spec.n_poses, s + block)))
        if why:
            raise TableError(f"spec {spec.name!r}: {why}; narrow the z or tilt axes, or give the model a "
                             "larger reach ([model.map] max_height_m)")


def build_text(spec):
    """One line on what a build of ``spec`` computes (the CLI's first line)."""
    what = (f"{spec.n_poses:,} coil-frame nodes of one coil's wrench" if spec.kind == "coil"
            else f"{spec.n_poses:,} poses x {spec.n_coils} coils")
    sym = ""
    if spec.n_computed < spec.n_poses:
        sym = (f" ({spec.n_computed:,} computed, the rest copied by symmetry"
               + (": yaw period" if spec.yaw_wraps else "") + (", x-y mirror" if spec.grid_sources.mirror else "") + ")")
    return f"building {spec.name}: {what}, axes " + " x ".join(f"{a.name}[{a.size}]" for a in spec.axes) + sym


def _build_locked(spec, out, jobs, backend, scheduler, resume, force, chunk_size, threads, progress, log, t0):
    parts = _Parts(out)
    if out.exists():
        if force:
            out.unlink()
        elif resume:
            info = describe_file(out)
            if info["spec"] != json.loads(spec.canonical()):
                raise TableError(f"{str(out)!r} is a finished table of a different spec; use --force "
                                 "to replace it or choose another --out")
            log(f"{out} is already complete; nothing to do")
            return {"path": str(out), "computed_poses": 0, "n_poses": spec.n_poses, "seconds": 0.0}
        else:
            raise TableError(f"{str(out)!r} exists; use --force to overwrite it or --resume to "
                             "finish an interrupted build")
    if parts.dir.exists():
        if force:
            parts.remove()
        elif not resume:
            raise TableError(f"an interrupted build of {str(out)!r} is in {str(parts.dir)!r}; use "
                             "--resume to continue it or --force to start over")
    log(build_text(spec))
    wm = _model_of(spec)
    check_reach(spec, wm)
    fmap = field_map_identity(wm)
    ident_old = parts.read_identity() if resume else None
    if ident_old is not None:
        if chunk_size is not None and chunk_size != ident_old.get("chunk_size"):
            log(f"resuming with the interrupted build's chunk size {ident_old.get('chunk_size')}")
        chunk_size = ident_old.get("chunk_size")
    chunk_size = int(chunk_size or DEFAULT_CHUNK)
    if chunk_size < 1:
        raise TableError(f"chunk size = {chunk_size}; expected >= 1")
    ident = parts.identity(spec, chunk_size, fmap)
    if ident_old is not None and ident_old != ident:
        changed = sorted(k for k in set(ident) | set(ident_old) if ident.get(k) != ident_old.get(k))
        raise TableError(f"the interrupted build in {str(parts.dir)!r} was made from a different "
                         f"{', '.join(changed)} (other code or inputs); its parts cannot be mixed with this "
                         "build's: use --force to start over")
    parts.start(ident)
    n = spec.n_computed
    n_chunks = -(-n // chunk_size)
    rows = lambda k: (min(n, (k + 1) * chunk_size) - k * chunk_size, 6, spec.n_coils)
    done = parts.done(n_chunks, rows) if resume else set()
    todo = [k for k in range(n_chunks) if k not in done]
    n_todo = sum(rows(k)[0] for k in todo)
    if done:
        log(f"resuming: {len(done)} of {n_chunks} chunks already done, {n_todo} poses to compute")
    cores = os.cpu_count() or 1
    threads = threads or max(1, cores // jobs)
    serial = jobs > 1 and backend == "threads"  # numba's parallel layer is not re-entrant
    job = ChunkJob(spec.digest(), spec.mover, spec.stator, spec.model, spec, chunk_size, threads, serial)
    bar = reporter(progress, f"build {spec.name}", "pose", total=n, initial=n - n_todo)
    try:
        for k, K in _run(job, todo, jobs, backend, scheduler):
            parts.write(k, K)
            bar.update(rows(k)[0])
    finally:
        bar.close()
    t_compute = time.perf_counter() - t0
    n_invalid = [0]

    def node_info(start, stop):
        nodes = spec.poses(start, stop)
        if spec.kind == "coil":  # the coil's face gap; valid = the coil does not cut the magnets
            clear = coil_face_gaps(spec, nodes)
            ok = ~coil_cuts_magnets(spec.mover, spec.stator.coil, nodes)
        else:
            clear = spec.mover.lowest_points(nodes)
            ok = clear >= 0.0
        n_invalid[0] += int((~ok).sum())
        return clear, ok

    tmp = Path(f"{out}.tmp{os.getpid()}")
    blocks = full_grid_blocks(spec, parts.read, chunk_size)
    write_table(tmp, spec, describe_identity(spec), blocks, node_info,
                {"field_map": fmap} if fmap is not None else None)
    os.replace(tmp, out)
    parts.remove()
    return {"path": str(out), "computed_poses": n_todo, "n_poses": spec.n_poses, "n_chunks": n_chunks,
            "seconds": time.perf_counter() - t0, "compute_seconds": t_compute,
            "n_invalid": n_invalid[0]}


def full_grid_blocks(spec, read_chunk, chunk_size, block_poses=4096, cache_chunks=32):
    """The full grid's K in flat order, in blocks, from the computed nodes' chunks
    (``read_chunk(k)`` -> (poses, 6, n)): computed nodes are taken as they are, the others
    copied from their source node, mirrored where ``spec.grid_sources`` says so. At most
    ``cache_chunks`` chunks are held at a time, so memory stays bounded by the chunk and
    block sizes, not by the table."""
    src = spec.grid_sources
    cache = {}
    for start in range(0, spec.n_poses, block_poses):
        stop = min(spec.n_poses, start + block_poses)
        rank, mirrored = src.sources(start, stop)
        out = np.empty((stop - start, 6, spec.n_coils))
        chunk = rank // chunk_size
        for k in np.unique(chunk):
            data = cache.pop(k, None)
            if data is None:
                data = read_chunk(int(k))
                if len(cache) >= cache_chunks:
                    cache.pop(next(iter(cache)))
            cache[k] = data  # most recently used last
            sel = np.flatnonzero(chunk == k)
            out[sel] = data[rank[sel] - k * chunk_size]
        if mirrored.any():
            out[mirrored] = mirror_K(out[mirrored], src.sigma)
        yield out


def _check_cluster(client, scheduler, wait_s=60):
    """Fail early, naming the process, when the cluster cannot run wrenchtab's tasks: a scheduler or
    worker without wrenchtab (or with another version) would otherwise leave the build waiting
    forever on tasks the scheduler cannot unpickle."""
    from wrenchtab.base.version import __version__
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except TimeoutError:
        raise TableError(f"no Dask worker joined the scheduler at {scheduler!r} within {wait_s} s") from None
    probe = "__import__('wrenchtab').__version__"  # eval is a builtin: it pickles by name everywhere
    try:
        found = {"the scheduler": client.run_on_scheduler(eval, probe)}
        found.update((f"worker {w}", v) for w, v in client.run(eval, probe).items())
    except ImportError as exc:
        raise TableError(f"a process of the Dask cluster cannot import wrenchtab ({exc}); install the same "
                         f"wrenchtab {__version__} on the scheduler and every worker") from None
    wrong = {k: v for k, v in found.items() if v != __version__}
    if wrong:
        raise TableError(f"the Dask cluster runs another wrenchtab than this client ({__version__}): "
                         + ", ".join(f"{k}: {v}" for k, v in wrong.items()))


def _run(job, todo, jobs, backend, scheduler):
    """Yield (k, K) for every chunk in ``todo``, in completion order."""
    if not todo:
        return
    if jobs == 1 and backend != "dask":
        for k in todo:
            yield compute_chunk(job, k)
        return
    import joblib
    if backend == "dask":
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise TableError("the dask backend needs the optional extra: pip install 'wrenchtab[dask]'") from None
        if scheduler is None:
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            cluster = None
            try:
                client = Client(scheduler, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise TableError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from None
        try:
            _check_cluster(client, scheduler)
            with joblib.parallel_config(backend="dask"):
                yield from joblib.Parallel(n_jobs=-1, return_as="generator_unordered")(
                    joblib.delayed(compute_chunk)(job, k) for k in todo)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    jl_backend = "loky" if backend == "processes" else "threading"
    yield from joblib.Parallel(n_jobs=jobs, backend=jl_backend, return_as="generator_unordered")(
        joblib.delayed(compute_chunk)(job, k) for k in todo)
