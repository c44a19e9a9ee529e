"""The import layers of ``python/dynslam`` (ARCHITECTURE.md): no module imports from a layer above
its own.

:data:`LAYERS` is the one place the order is written down. A module belongs to the unit named by
the first component of its path under ``dynslam`` (``dynslam.io.datasets.carmen`` is in ``io``);
it may import its own unit and any unit of a lower layer. Units of the same layer are independent
of each other (``eval`` and ``viz`` do not import ``devices``). Every import counts, also those
inside functions and under ``TYPE_CHECKING``: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "dynslam"

#: Lowest first. ``""`` is the package's own ``__init__`` (the public API that re-exports from
#: below); nothing may import it.
LAYERS: list[tuple[str, ...]] = [
    ("_core",),
    ("errors", "geometry", "records"),
    ("io",),
    # Devices read scans into io's Scan; scoring and pictures only read records and files.
    ("devices", "eval", "viz"),
    ("perception",),
    ("navigation",),
    ("autonomy",),
    # The two drivers: the simulator's closed loop, then the live robot (whose end-to-end runner
    # drives the simulated robot).
    ("sim",),
    ("live",),
    ("cli",),
    ("",),
]

RANK = {unit: rank for rank, units in enumerate(LAYERS) for unit in units}


def module_name(path: Path) -> str:
    """``python/dynslam/io/datasets/carmen.py`` -> ``dynslam.io.datasets.carmen``."""
    parts = ["dynslam", *path.relative_to(PACKAGE).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def unit(module: str) -> str:
    """The unit of a ``dynslam`` module: ``dynslam.io.datasets`` -> ``io``; ``dynslam`` -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imported_modules(module: str, source: str, is_package: bool = False) -> list[tuple[int, str]]:
    """``(line, module)`` of every ``dynslam`` module that ``source`` imports. ``from dynslam
    import x`` imports ``dynslam.x`` when ``x`` is a unit, else the package itself."""
    found = []
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "dynslam"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "dynslam":
                continue
            if target == "dynslam":
                found += [(node.lineno, f"dynslam.{a.name}" if a.name in RANK else "dynslam") for a in node.names]
            else:
                found.append((node.lineno, target))
    return found


def violations(module: str, source: str, is_package: bool = False) -> list[str]:
    """What is wrong with the imports of ``module``: an import from a layer above (or from
    another unit of its own layer), or a unit that is in no layer."""
    src = unit(module)
    if src not in RANK:
        return [f"{module}: unit {src!r} is in no layer of LAYERS"]
    problems = []
    for line, target in imported_modules(module, source, is_package):
        dst = unit(target)
        if dst == src:
            continue
        if dst not in RANK:
            problems.append(f"{module}:{line}: imports {target}, whose unit {dst!r} is in no layer")
        elif RANK[dst] >= RANK[src]:
            where = "the same layer" if RANK[dst] == RANK[src] else "a layer above"
            problems.append(f"{module}:{line}: imports {target} ({dst or 'dynslam'}), from {where}")
    return problems


def test_no_module_imports_from_a_layer_above() -> None:
    modules = sorted(PACKAGE.rglob("*.py"))
    assert len(modules) > 50  # the package was found
    problems = [
        p for path in modules for p in violations(module_name(path), path.read_text(), path.name == "__init__.py")
    ]
    assert problems == []


def test_every_unit_of_the_package_has_a_layer() -> None:
    units = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir() if p.suffix == ".py" or (p / "__init__.py").is_file()}
    units.discard("__init__")
    units.add("_core")  # the compiled extension and its stubs
    assert units <= set(RANK), units - set(RANK)


@pytest.mark.parametrize(
    ("module", "source", "expected"),
    [
        # Perception reaching up into navigation (the inversion issue 14 names), even lazily.
        (
            "dynslam.perception.occupancy",
            "def f():\n    from dynslam.navigation import Navigator\n",
            ["dynslam.perception.occupancy:2: imports dynslam.navigation (navigation), from a layer above"],
        ),
        # A device importing the simulator.
        (
            "dynslam.devices.lidar.emulator",
            "from dynslam import sim\n",
            ["dynslam.devices.lidar.emulator:1: imports dynslam.sim (sim), from a layer above"],
        ),
        # Scoring importing a device: the same layer, another unit.
        (
            "dynslam.eval.slam",
            "import dynslam.devices.radio\n",
            ["dynslam.eval.slam:1: imports dynslam.devices.radio (devices), from the same layer"],
        ),
        # The public API re-exports from below; nothing imports it.
        (
            "dynslam.cli.logs",
            "from dynslam import __version__\n",
            ["dynslam.cli.logs:1: imports dynslam (dynslam), from a layer above"],
        ),
        # A relative import resolves to its module.
        (
            "dynslam.io.worlds",
            "from ..sim.world import simulate\n",
            ["dynslam.io.worlds:1: imports dynslam.sim.world (sim), from a layer above"],
        ),
        ("dynslam.gadgets", "", ["dynslam.gadgets: unit 'gadgets' is in no layer of LAYERS"]),
        # Allowed: downwards, within the unit, and packages outside dynslam.
        (
            "dynslam.live.loop",
            "import numpy\nfrom dynslam import _core\nfrom dynslam.live.config import LiveConfig\n"
            "from dynslam.perception.perception import Perception\nfrom dynslam.devices.lidar import LdOemClient\n",
            [],
        ),
    ],
)
def test_the_check_finds_imports_from_above(module: str, source: str, expected: list[str]) -> None:
    assert violations(module, source) == expected
