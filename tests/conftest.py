import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def known_maps():
    """map1 and map2 prepared once with Table 1's coefficients."""
    from shared.planning.planners import KnownMap
    from shared.world.model import load_world

    return {name: KnownMap.build(load_world(name)) for name in ("map1", "map2")}


def run_cli(*args, cwd=None):
    """Run `agpf` in a subprocess; returns (exit code, last stdout line as JSON, stderr)."""
    import json
    import subprocess

    proc = subprocess.run([sys.executable, "-m", "agpf.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    return proc.returncode, (json.loads(lines[-1]) if lines else None), proc.stderr
