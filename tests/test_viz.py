"""The visualisers of the closed loop: rerun recording, summary picture, summary table."""

from __future__ import annotations

import struct
import warnings

import numpy as np
import pytest

from dynslam.records import CycleRecord, GridSnapshot, ObjectRecord, RunRecord
from dynslam.viz import NullVisualizer, RerunVisualizer, Visualizer, grid_to_grey

N_CYCLES = 6


def _grid() -> GridSnapshot:
    cells = np.full((40, 60), -1, dtype=np.int8)
    cells[5:35, 5:55] = 0
    cells[10, 10:50] = 100
    return GridSnapshot(cells=cells, origin=(-1.5, -1.0), resolution=0.05)


def _cycles() -> list[CycleRecord]:
    rng = np.random.default_rng(1)
    out = []
    for i in range(N_CYCLES):
        pts = rng.uniform(-1.0, 1.0, size=(50, 2))
        dyn = np.zeros(50, dtype=bool)
        dyn[:5] = True
        path = np.column_stack((np.linspace(0.1 * i, 2.0, 20), np.full(20, 0.1 * i)))
        out.append(
            CycleRecord(
                index=i,
                stamp=0.1 * i,
                pose=(0.1 * i, 0.0, 0.05 * i),
                true_pose=(0.1 * i, 0.01, 0.05 * i),
                points=pts,
                dynamic=dyn,
                objects=[
                    ObjectRecord((0.5, 0.5), (0.3, 0.3, 0.7, 0.7), 1 if i else None, (0.2, 0.0)),
                    ObjectRecord((-0.5, 0.2), (-0.7, 0.0, -0.3, 0.4), 2, None),
                ],
                predictions=[(1, np.array([[0.6, 0.5], [0.7, 0.5], [0.8, 0.5]]))] if i else [],
                path=path,
                replan={0: "start", 3: "object"}.get(i),
                stopped=i == 4,
                evasive=False,
                goal=(2.0, 0.0),
                command=(0.3, 0.0, 0.0),
                grid=_grid() if i % 3 == 0 else None,
                cycle_ms=10.0 + i,
                movers=[(7, 0.5, 0.5, 0.25)],
            )
        )
    return out


def _run() -> RunRecord:
    traj = np.array([[0.1 * i, 0.0, 0.0] for i in range(N_CYCLES)])
    return RunRecord(
        grid=_grid(),
        trajectory=traj,
        true_trajectory=traj + [0.0, 0.01, 0.0],
        mover_tracks={7: np.array([[0.5, 0.5], [0.6, 0.55], [0.7, 0.6]])},
        object_centers=np.array([[0.5, 0.5], [0.6, 0.5], [-0.5, 0.2]]),
        object_tracks=np.array([1, 1, -1]),
        goals=[(2.0, 0.0)],
        stops=[(0.4, 0.0)],
        metrics={"collisions": 0, "goal_reached": True, "coverage": 0.42, "time_s": 0.6},
        title="synthetic",
    )


def _read_rrd(path):
    """Entity path -> chunks, read back with rerun's own RRD reader (rerun.chunk.RrdReader)."""
    from rerun.chunk import RrdReader

    chunks: dict[str, list] = {}
    for ch in RrdReader(str(path)).stream().to_chunks():
        chunks.setdefault(ch.entity_path, []).append(ch)
    return chunks


def test_rerun_recording_has_expected_entities(tmp_path):
    out = tmp_path / "t.rrd"
    viz = RerunVisualizer(path=out)
    assert isinstance(viz, Visualizer)
    viz.begin("synthetic", (-1.5, -1.0, 1.5, 1.0))
    for c in _cycles():
        viz.log_cycle(c)
    viz.finish(_run())
    viz.close()
    viz.close()  # twice is fine
    assert out.stat().st_size > 0

    from rerun.chunk import RrdReader

    assert RrdReader(str(out)).blueprints(), "blueprint not saved with the recording"
    chunks = _read_rrd(out)
    for entity in (
        "/world/map",
        "/world/robot/scan/static",
        "/world/robot/scan/dynamic",
        "/world/robot/body",
        "/world/objects",
        "/world/predictions",
        "/world/path",
        "/world/replans",
        "/world/robot",
        "/world/robot_truth",
        "/world/people_truth",
        "/world/goal",
        "/world/trajectory",
        "/events",
        "/metrics/cycle_ms",
        "/metrics/speed",
    ):
        assert entity in chunks, f"{entity} missing; have {sorted(chunks)}"

    # One cycle_ms sample per cycle, on the "cycle" and "time" timelines.
    cycles, values = [], []
    for ch in chunks["/metrics/cycle_ms"]:
        assert {"cycle", "time"} <= set(ch.timeline_names)
        rb = ch.to_record_batch()
        cycles += rb.column("cycle").to_pylist()
        col = [n for n in rb.schema.names if n.endswith("scalars")][0]
        values += [v[0] for v in rb.column(col).to_pylist()]
    assert sorted(cycles) == list(range(N_CYCLES))
    assert sorted(values) == [10.0 + i for i in range(N_CYCLES)]

    # Grids at cycles 0 and 3, and the final one from finish(); each with its transform.
    map_rows = sum(ch.num_rows for ch in chunks["/world/map"])
    assert map_rows == 3
    names = set()
    for ch in chunks["/world/map"]:
        names |= set(ch.to_record_batch().schema.names)
    assert {"Image:buffer", "Transform3D:scale", "Transform3D:translation"} <= names

    # Two re-plans (start, object), one of which left an earlier path behind.
    assert sum(ch.num_rows for ch in chunks["/world/replans"]) == 1
    texts = []
    for ch in chunks["/events"]:
        rb = ch.to_record_batch()
        col = [n for n in rb.schema.names if n.endswith(":text")][0]
        texts += [t[0] if isinstance(t, list) else t for t in rb.column(col).to_pylist()]
    assert any("re-plan: start" in t for t in texts)
    assert any("re-plan: object" in t for t in texts)
    assert any("stopped" in t for t in texts)


def test_two_recordings_side_by_side(tmp_path):
    a = RerunVisualizer(path=tmp_path / "a.rrd", grid_every=2)
    b = RerunVisualizer(path=tmp_path / "b.rrd")
    for v in (a, b):
        v.begin("x", None)
    for c in _cycles()[:3]:
        a.log_cycle(c)
    for c in _cycles():
        b.log_cycle(c)
    a.close()
    b.close()
    ca, cb = _read_rrd(tmp_path / "a.rrd"), _read_rrd(tmp_path / "b.rrd")
    assert sum(ch.num_rows for ch in ca["/metrics/cycle_ms"]) == 3
    assert sum(ch.num_rows for ch in cb["/metrics/cycle_ms"]) == N_CYCLES


def test_spawn_without_display_falls_back_to_file(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.warns(RuntimeWarning):
        viz = RerunVisualizer(path=tmp_path / "s.rrd", spawn=True)
    assert not viz.spawned
    viz.begin("s", None)
    viz.log_cycle(_cycles()[0])
    viz.close()
    assert "/world/robot" in _read_rrd(tmp_path / "s.rrd")


def test_null_visualizer():
    v = NullVisualizer()
    assert isinstance(v, Visualizer)
    v.begin("x", None)
    for c in _cycles():
        v.log_cycle(c)
    v.finish(_run())
    v.close()


def test_grid_to_grey():
    cells = np.array([[-1, 0, 100, 50]], dtype=np.int8)
    assert grid_to_grey(cells).tolist() == [[160, 255, 0, 128]]


def test_summary_png(tmp_path):
    pytest.importorskip("matplotlib")
    from dynslam.viz.summary import write_summary_png

    out = write_summary_png(_run(), tmp_path / "sub" / "summary.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert width >= 600 and height >= 400
    assert len(data) > 10_000

    # No true trajectory, no metrics, empty grid: still a picture.
    run = _run()
    run.true_trajectory = None
    run.metrics = {}
    run.mover_tracks = {}
    run.object_centers = np.zeros((0, 2))
    run.object_tracks = np.zeros(0, dtype=int)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out2 = write_summary_png(run, tmp_path / "bare.png")
    assert out2.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_summary_table():
    from dynslam.viz.summary import format_summary_table

    one = format_summary_table({"collisions": 0, "goal_reached": True, "coverage": 0.4213})
    lines = one.splitlines()
    assert lines[0].split() == ["metric", "value"]
    assert any(ln.split() == ["goal_reached", "yes"] for ln in lines)
    assert any(ln.split() == ["coverage", "0.421"] for ln in lines)
    assert len({len(ln) for ln in lines}) == 1  # aligned

    many = format_summary_table(
        [
            {"scenario": "corridor", "collisions": 0, "time_s": 12.5},
            {"scenario": "crossing", "collisions": 1, "replans": 4},
        ]
    )
    rows = many.splitlines()
    assert rows[0].split() == ["scenario", "collisions", "replans", "time_s"]
    assert rows[2].split() == ["corridor", "0", "-", "12.5"]
    assert rows[3].split() == ["crossing", "1", "4", "-"]
    assert format_summary_table({}) == "(no metrics)"
    assert format_summary_table([]) == "(no runs)"


def test_bad_record_warns_but_does_not_raise(tmp_path):
    viz = RerunVisualizer(path=tmp_path / "bad.rrd")
    viz.begin("bad", None)
    bad = _cycles()[1]
    bad.pose = (0.0,)  # type: ignore[assignment]
    with pytest.warns(RuntimeWarning, match="rerun logging failed"):
        viz.log_cycle(bad)
    viz.log_cycle(_cycles()[2])
    viz.close()
    assert "/metrics/cycle_ms" in _read_rrd(tmp_path / "bad.rrd")


def test_summary_legend_and_metrics_sit_beside_the_map():
    pytest.importorskip("matplotlib")
    from dynslam.viz.summary import summary_figure

    run = _run()
    fig = summary_figure(run)
    ax, side = fig.axes
    assert ax.get_legend() is None and not ax.texts, "nothing drawn over the map"
    labels = [t.get_text() for t in side.get_legend().get_texts()]
    tracks = {int(t) for t in np.asarray(run.object_tracks).reshape(-1) if t >= 0}
    keyed = [label for label in labels if label.strip().startswith("track ")]
    assert keyed and len(keyed) == min(len(tracks), 6), labels
    assert all(int(label.split()[-1]) in tracks for label in keyed)
    assert side.texts and "collisions" in side.texts[0].get_text()
    # The box lies right of the map.
    assert side.get_position().x0 > ax.get_position().x1


def test_summary_panel_of_an_exploration_says_explore():
    from dynslam.viz.summary import panel_lines

    explore = panel_lines({"mode": "explore", "goal_reached": None, "time_to_goal_s": None, "coverage": 0.99, "collisions": 0})
    assert explore[0] == "mode: explore"
    assert not any(line.startswith(("goal_reached", "time_to_goal_s")) for line in explore)
    assert "coverage: 0.99" in explore and "collisions: 0" in explore
    goal = panel_lines({"mode": "goal", "goal_reached": True, "collisions": 0})
    assert goal[0] == "goal_reached: yes"


def test_rerun_robot_is_a_frame_with_its_scan_and_velocity_arrows(tmp_path):
    from dynslam.geometry import to_body

    out = tmp_path / "frames.rrd"
    viz = RerunVisualizer(path=out)
    viz.begin("frames", (-1.5, -1.0, 1.5, 1.0))
    cycles = _cycles()
    for c in cycles:
        viz.log_cycle(c)
    viz.close()
    chunks = _read_rrd(out)

    def column(entity: str, suffix: str) -> list:
        values = []
        for ch in chunks[entity]:
            rb = ch.to_record_batch()
            names = [n for n in rb.schema.names if n.endswith(suffix)]
            values += rb.column(names[0]).to_pylist() if names else []
        return values

    translations = column("/world/robot", "translation")
    np.testing.assert_allclose([t[0][:2] for t in translations], [c.pose[:2] for c in cycles], atol=1e-6)
    # The static returns of the last cycle, in its robot frame.
    last = cycles[-1]
    logged = np.array(column("/world/robot/scan/static", "positions")[-1])
    expected = to_body(last.pose, last.points[~last.dynamic])
    np.testing.assert_allclose(logged, expected, atol=1e-5)
    # One arrow a cycle, for the object whose track knows its velocity (0.2, 0).
    vectors = column("/world/velocities", "vectors")
    assert len(vectors) == N_CYCLES
    np.testing.assert_allclose(np.array(vectors).reshape(-1, 2), np.tile([0.2, 0.0], (N_CYCLES, 1)), atol=1e-6)
