"""World files and built-in scenarios in, a core :class:`~dynslam._core.Simulator` out.

A world is read here, under ``io/``, because it is a file format like a log: the lidar emulator
(``devices/``) and the simulator's drivers (``sim/``) both start from one.
"""

from __future__ import annotations

from pathlib import Path

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.io.config import read_text

__all__ = ["DEFAULT_SCENARIO", "NOISE_MODELS", "check_name", "load_simulator", "scenario_names"]

#: The scenario run when none is named.
DEFAULT_SCENARIO: str = _core.DEFAULT_SCENARIO
#: The lidar noise models a world's ``[lidar] noise`` (or the ``noise=`` override) may name:
#: ``ideal`` (exact geometry and poses, the default) and ``realistic`` (range noise growing with
#: range and incidence, mixed pixels, jitter, reflectivity dropouts, drifting logged poses).
NOISE_MODELS: tuple[str, ...] = ("ideal", "realistic")


def scenario_names() -> list[str]:
    """Names of the built-in scenarios, the default first."""
    return list(_core.scenario_names())


def load_simulator(
    scenario: str | Path, seed: int = 0, noise: str | None = None
) -> _core.Simulator:
    """A simulator for a built-in scenario name or a world file (``.toml`` or ``.json``).

    ``noise`` (``"ideal"`` or ``"realistic"``) overrides the world's ``[lidar] noise``; ``None``
    keeps it (``ideal`` unless the world says otherwise). A world file must be UTF-8 and its
    ``name``, which names the output files, a plain file stem (see :func:`check_name`).
    """
    if seed < 0:
        raise DynslamError(f"seed must be >= 0, got {seed}")
    if noise is not None and noise not in NOISE_MODELS:
        raise DynslamError(f"noise must be one of {', '.join(NOISE_MODELS)}, got {noise!r}")
    path = Path(scenario)
    if path.suffix.lower() in (".toml", ".json"):
        text = read_text(path, "world file")
        if path.suffix.lower() == ".toml":
            sim = _core.Simulator.from_toml(text, str(path), seed, noise)
        else:
            sim = _core.Simulator.from_json(text, str(path), seed, noise)
        check_name(sim.name, str(path))
        return sim
    return _core.Simulator.scenario(str(scenario), seed, noise)


def check_name(name: str, source: str) -> None:
    """Raise :class:`DynslamError` unless the world ``name`` is a plain file stem: the outputs are
    ``NAME.clf`` and ``NAME.truth.json`` inside the output folder, so it must not be empty, start
    with a dot (hidden files, ``..``), hold a path separator or a control character, or exceed
    200 bytes (file names end at 255 with the suffixes added)."""
    bad = [c for c in name if c in "/\\" or ord(c) < 32 or ord(c) == 127]
    problem = (
        "is empty" if not name
        else "starts with '.'" if name.startswith(".")
        else f"holds {bad[0]!r}" if bad
        else "is longer than 200 bytes" if len(name.encode("utf-8")) > 200
        else None
    )  # fmt: skip
    if problem is not None:
        raise DynslamError(
            f"{source}: name {name!r} {problem}; it names the output files NAME.clf and "
            "NAME.truth.json, so it must be a plain file name"
        )
