"""``check``: preprocess stage files or manifest variants and compile them on the real compilers.

gl330 texts go to Mesa (moderngl, linked with a partner stage when alone) and, as a second
opinion, to glslangValidator; es300 texts go to glslangValidator.  Preprocessing errors are
diagnostics like any other.  Variants are compiled once per unique program, on Dask distributed
(``check_cluster.py``: a local cluster or ``--scheduler``), with results cached on disk; each
error names the variants whose program produced it.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field, replace

from .compilers import CompilerSet, drop_summaries  # noqa: F401  (drop_summaries: part of check's API)
from .diagnostics import Diagnostic
from .errors import ShaderSourceError, UsageError
from .preprocess import Preprocessor

STAGE_BY_SUFFIX = {".vert": "vertex", ".frag": "fragment", ".geom": "geometry", ".comp": "compute"}


def find_stage_files(root: str) -> list[str]:
    out = []
    for dirpath, dirnames, files in os.walk(root):
        dirnames.sort()
        out += [os.path.join(dirpath, f) for f in sorted(files) if os.path.splitext(f)[1] in STAGE_BY_SUFFIX]
    return out


def targets_for(target: str | None) -> list[str]:
    return ["gl330", "es300"] if target == "all" else [target or "gl330"]


@dataclass
class CheckReport:
    diagnostics: list[Diagnostic] = field(default_factory=list)
    checked: int = 0            # (text, target) pairs compiled
    skipped: list[str] = field(default_factory=list)
    compiled: int = 0           # check --variants: programs sent to the workers
    cached: int = 0             # ... and programs whose diagnostics came from the cache
    workers: int = 0
    seconds: float = 0.0

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.severity == "error"]

    def summary(self) -> str:
        warnings = sum(d.severity == "warning" for d in self.diagnostics)
        text = f"checked {self.checked} text(s): {len(self.errors)} error(s), {warnings} warning(s)"
        if self.compiled or self.cached:
            rate = f" ({self.compiled / self.seconds:.0f}/s)" if self.compiled and self.seconds else ""
            where = f" on {self.workers} worker(s)" if self.workers else ""
            text += (f"\n  compiled {self.compiled} program(s){where} in {self.seconds:.1f} s{rate}, "
                     f"{self.cached} from cache")
        return text + "".join(f"\n  skipped {s}" for s in self.skipped)


def error_diagnostic(err: ShaderSourceError, what: str = "") -> Diagnostic:
    site = err.site
    return Diagnostic("error", err.message + (f" [{what}]" if what else ""), vendor="shaderkit",
                      path=site.path if site else None, line=site.line if site else None,
                      column=site.column if site else None,
                      included_from=tuple((s.path, s.line) for s in err.included_from))


def check_files(files, *, include_dirs=(), defines=None, target=None) -> CheckReport:
    report = CheckReport()
    pp = Preprocessor(include_dirs)
    compilers = CompilerSet()
    for path in files:
        stage = STAGE_BY_SUFFIX.get(os.path.splitext(path)[1])
        if stage is None:
            raise UsageError(f"{path}: not a stage file (.vert .frag .geom .comp); .glsl files are include-only")
        for t in targets_for(target):
            try:
                unit = pp.preprocess(path, defines=defines, target=t)
            except UsageError as err:
                if target == "all" and "declares" in str(err):
                    report.skipped.append(f"{path} for {t}: {err}")
                    continue
                raise
            except ShaderSourceError as err:
                report.diagnostics.append(error_diagnostic(err, t))
                continue
            report.diagnostics += compilers.compile({stage: unit}, t)
            report.checked += 1
    return report


# -- variants on Dask distributed (check_cluster.py) ----------------------------------------
def _batch_size(n: int, workers: int) -> int:
    # a compile takes tens of ms: batches keep the scheduler's per-task cost small, while
    # several per worker keep them balanced and the progress bar moving
    return max(1, min(32, -(-n // (workers * 8))))


class _Progress:
    def __init__(self, total: int, show):
        self.done, self.total, self.bar, self.call = 0, total, None, None
        if callable(show):
            self.call = show
        elif show and total:
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit="program", file=sys.stderr, dynamic_ncols=True,
                            desc="compiling", leave=False)

    def update(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
        if self.call is not None:
            self.call(self.done, self.total)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def check_variants(manifest_path: str, which="all", targets=None, jobs: int | None = None,
                   progress=None, scheduler: str | None = None, cache_dir: str | None = None,
                   use_cache: bool = True) -> CheckReport:
    """Compile every unique program of the selected variants once, on a Dask cluster.

    ``scheduler``: an existing cluster's address (``tcp://HOST:PORT``), else a LocalCluster of
    ``jobs`` worker processes (default: one per core).  ``progress``: True/False for the bar
    on stderr (default: when stderr is a terminal), or a callable ``(done, total)``.
    """
    import time

    from .build import IncrementalBuilder
    from .check_cluster import Cluster, DiskCache, default_cache_dir, exact_hash, identities

    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs {jobs}: need at least one worker")
    if jobs is not None and scheduler is not None:
        raise UsageError("--jobs sets the local workers; with --scheduler the cluster's workers compile")
    start = time.perf_counter()
    builder = IncrementalBuilder(manifest_path, variants=which, targets=targets)
    builds = builder.build()
    by_program: dict[tuple[str, str], list] = {}
    for (key, target), b in builds.items():
        by_program.setdefault((target, b.program_hash), []).append(key)
    programs = {}
    for (target, phash), keys in sorted(by_program.items()):
        units = builds[(keys[0], target)].units
        programs[f"{target}:{phash}"] = (target, phash, units, exact_hash(units))
    cache = DiskCache(cache_dir or default_cache_dir()) if use_cache else None
    results: dict[str, list[Diagnostic]] = {}
    cluster = None
    report = CheckReport()
    try:
        used = sorted({t for t, *_ in programs.values()})
        if cache is not None and programs:
            # local workers have this machine's drivers: learn them here, and start no
            # cluster at all when every program is cached
            ids = identities(used) if scheduler is None else None
            if ids is None:
                cluster = Cluster(scheduler, jobs or 1)
                ids = cluster.identities(used)
            if ids is not None:
                for ident, (target, phash, _, exact) in programs.items():
                    hit = cache.get(phash, target, ids[target], exact)
                    if hit is not None:
                        results[ident] = hit
        pending = [i for i in programs if i not in results]
        report.cached = len(results)
        if pending:
            if cluster is None:
                workers = jobs or max(1, min(len(pending), os.cpu_count() or 1))
                cluster = Cluster(scheduler, workers)
            report.workers = cluster.workers
            size = _batch_size(len(pending), report.workers)
            batches = [pending[k:k + size] for k in range(0, len(pending), size)]
            results.update(_run_batches(cluster, cache, programs, batches, progress))
        report.compiled = len(pending)
    except KeyboardInterrupt:
        if cluster is not None:
            cluster.kill_local_workers()
        raise
    finally:
        if cluster is not None:
            cluster.close()
    report.seconds = time.perf_counter() - start
    for ident in sorted(programs):
        target, phash, _, _ = programs[ident]
        names = sorted(str(k) for k in by_program[(target, phash)])
        shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
        report.diagnostics += [replace(d, message=f"{d.message} [{target}: {shown}]", variants=tuple(names))
                               for d in results[ident]]
        report.checked += 1
    return report


def _run_batches(cluster, cache, programs: dict, batches: list, progress) -> dict:
    from distributed import as_completed

    from .check_cluster import pack

    show = progress if progress is not None else sys.stderr.isatty()
    bar = _Progress(sum(map(len, batches)), show)
    results = {}
    try:
        futures = []
        for k, batch in enumerate(batches):
            payload = pack([(i, programs[i][0], programs[i][2]) for i in batch])
            futures.append(cluster.submit(payload, key=f"shaderkit-check-{k}-{os.urandom(4).hex()}"))
        for fut in as_completed(futures, loop=cluster.client.loop):
            ids, done = fut.result()
            for ident, diags in done:
                results[ident] = diags
                if cache is not None:
                    target, phash, _, exact = programs[ident]
                    cache.put(phash, target, ids[target], exact, diags)
            bar.update(len(done))
            fut.release()
    finally:
        bar.close()
    return results
