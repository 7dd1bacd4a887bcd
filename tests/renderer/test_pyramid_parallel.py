"""The pyramid builder in parallel (issue 15, item 2): this process and its spawned helpers write
the same bytes as one process; small builds start no helper; an interrupt leaves only whole tiles
and stops the helpers; a rerun completes the folder.

The parent's source is slowed here (a sleep per tile, no CPU) so that the helper, however long it
takes to start on a loaded machine, gets tiles to make: the tests then see tiles from both sides.
"""

from __future__ import annotations

import multiprocessing
import time

import pytest

ZOOMS = (0, 9)  # 153 tiles of the Austria DEM, 11 of them without data


class _SlowSource:
    """The parent's tile source, ``delay`` seconds slower per tile (helpers open their own);
    ``interrupt_after`` tiles: then a KeyboardInterrupt, as a Ctrl-C would raise."""

    def __init__(self, inner, delay: float, interrupt_after: int | None = None):
        self._inner, self._delay, self._left = inner, delay, interrupt_after

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def height_tile(self, tile):
        if self._left is not None:
            if self._left == 0:
                raise KeyboardInterrupt
            self._left -= 1
        time.sleep(self._delay)
        return self._inner.height_tile(tile)


def _slow_parent(monkeypatch, delay: float, interrupt_after: int | None = None) -> None:
    from shaderkit.renderer.terrain import pyramid

    opened = pyramid._open_source
    monkeypatch.setattr(pyramid, "_open_source", lambda dem: _SlowSource(opened(dem), delay, interrupt_after))


def _files(root) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.glob("*/*/*.png"))}


@pytest.fixture(scope="module")
def single_process(austria_dem_path, tmp_path_factory):
    from shaderkit.renderer.terrain.pyramid import build_pyramid

    out = tmp_path_factory.mktemp("jobs1") / "tiles"
    summary = build_pyramid(austria_dem_path, out, zooms=ZOOMS, jobs=1, progress=False)
    assert summary.processes == 1 and summary.by_helpers == 0
    return out, summary


def test_jobs_2_writes_the_same_bytes_as_jobs_1(single_process, austria_dem_path, tmp_path, monkeypatch):
    from shaderkit.renderer.terrain.pyramid import build_pyramid, read_metadata

    ref, ref_summary = single_process
    _slow_parent(monkeypatch, 0.02)
    out = tmp_path / "tiles"
    summary = build_pyramid(austria_dem_path, out, zooms=ZOOMS, jobs=2, progress=False,
                            min_tiles_per_helper=1)
    assert summary.processes == 2
    assert 0 < summary.by_helpers < summary.tiles  # both processes made tiles
    assert (summary.written, summary.nodata, summary.bytes) == (ref_summary.written, ref_summary.nodata,
                                                                ref_summary.bytes)
    assert _files(out) == _files(ref)
    assert read_metadata(out) == read_metadata(ref)
    assert not list(out.rglob("*.part")) and not multiprocessing.active_children()


def test_small_builds_start_no_helper(austria_dem_path, tmp_path):
    from shaderkit.renderer.terrain.pyramid import MIN_TILES_PER_HELPER, build_pyramid, helpers_for

    assert helpers_for(MIN_TILES_PER_HELPER - 1, 2) == 0
    assert helpers_for(MIN_TILES_PER_HELPER, 2) == 1
    assert helpers_for(100 * MIN_TILES_PER_HELPER, 4) == 3  # never more than jobs - 1
    assert helpers_for(2 * MIN_TILES_PER_HELPER, 8) == 2  # sized by the work
    assert helpers_for(100 * MIN_TILES_PER_HELPER, 1) == 0
    summary = build_pyramid(austria_dem_path, tmp_path / "t", zooms=ZOOMS, jobs=2, progress=False)
    assert summary.processes == 1 and summary.by_helpers == 0 and summary.jobs == 2
    assert "1 process(es) (jobs 2)" in summary.line()


def test_interrupt_leaves_whole_tiles_and_a_rerun_completes(single_process, austria_dem_path, tmp_path,
                                                           monkeypatch):
    from shaderkit.renderer.terrain.pyramid import build_pyramid

    ref, _ = single_process
    out = tmp_path / "tiles"
    _slow_parent(monkeypatch, 0.02, interrupt_after=10)  # before the helper is up
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        build_pyramid(austria_dem_path, out, zooms=ZOOMS, jobs=2, progress=False, min_tiles_per_helper=1)
    assert time.perf_counter() - t0 < 30.0  # not the whole build: the rest was cancelled
    assert not multiprocessing.active_children()  # the helper has stopped
    assert not list(out.rglob("*.part"))
    done = _files(out)
    expected = _files(ref)
    assert 0 < len(done) < len(expected)
    assert all(expected[name] == data for name, data in done.items())  # every file whole
    monkeypatch.undo()
    again = build_pyramid(austria_dem_path, out, zooms=ZOOMS, jobs=1, progress=False)
    assert again.existing == len(done) and again.written == len(expected) - len(done)
    assert _files(out) == expected
