"""The README's Python blocks run as written, and the API it names is reachable after a
plain ``import planner``."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.parametrize("block", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_python_block_runs(block):
    exec(compile(block, str(README), "exec"), {})


def test_every_module_the_readme_names_is_an_attribute_of_planner():
    import planner
    named = set(re.findall(r"planner\.([a-z_]+)\.", README.read_text()))
    assert named, "the README names no modules"
    for name in sorted(named):
        assert hasattr(planner, name), name
    assert callable(planner.compare.run_comparison)          # the module, not a function


def test_version_and_module_entry_point():
    import subprocess
    import sys

    import planner
    out = subprocess.run([sys.executable, "-m", "planner", "--version"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"planner {planner.__version__}"
    bare = subprocess.run([sys.executable, "-m", "planner"], capture_output=True, text=True,
                          timeout=60)
    assert bare.returncode == 2 and bare.stderr.startswith("usage: planner")
