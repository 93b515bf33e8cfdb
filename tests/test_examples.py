"""The API examples and the README's code run as written, from a folder outside the repository.

Each ``examples/*.py`` runs as a script in a fresh interpreter whose working directory is a
temporary folder (an example must not depend on where it is started); the README's ``python``
blocks run the same way, concatenated in order into one script (the components block continues
the quickstart), so a README whose code drifts from the API fails here.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.DOTALL | re.MULTILINE)


def run_script(path: Path, cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    """``python path`` in ``cwd`` with one torch thread; fails the test on a non-zero exit."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    env.pop("PYTHONPATH", None)  # the installed package, not the test session's path
    proc = subprocess.run(
        [sys.executable, str(path)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, f"{path.name} exited {proc.returncode}:\n{proc.stderr[-4000:]}"
    return proc


def readme_python_blocks(text: str) -> list[str]:
    """The bodies of the ```` ```python ```` fenced blocks of a Markdown text, in order."""
    return PYTHON_BLOCK.findall(text)


def test_readme_python_blocks_and_printed_shapes_are_found() -> None:
    blocks = readme_python_blocks("a\n```python\nx = 1\n```\n```bash\nls\n```\n```python\ny\n```\n")
    assert blocks == ["x = 1\n", "y\n"]
    code = "print(a.shape)  # [b]: torch.Size([4, 2])\nprint(b)  # torch.Size([3])\n"
    code += "b  # torch.Size([1])\n"
    assert printed_shapes(code) == ["torch.Size([4, 2])", "torch.Size([3])"]


def test_there_are_api_examples() -> None:
    assert ROOT / "examples" / "compose_modules.py" in EXAMPLES


def check_compose_modules(stdout: str) -> None:
    """The demo's last line is the SAC update's losses: numbers, and finite."""
    last = stdout.strip().splitlines()[-1]
    assert last.startswith("one SAC update"), stdout
    losses = dict(re.findall(r"'([\w/]+)': ([-+\d.e]+|nan|inf)", last))
    assert {"loss/actor", "loss/qvalue"} <= losses.keys(), last
    assert all(math.isfinite(float(v)) for v in losses.values()), last


#: what an example's output must show beyond a zero exit status and some output
OUTPUT_CHECKS = {"compose_modules": check_compose_modules}


@pytest.mark.integration
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_from_another_folder(path: Path, tmp_path: Path) -> None:
    proc = run_script(path, cwd=tmp_path)
    assert proc.stdout.strip(), f"{path.name} printed nothing"
    OUTPUT_CHECKS.get(path.stem, lambda stdout: None)(proc.stdout)


def printed_shapes(code: str) -> list[str]:
    """The ``torch.Size([...])`` a block's ``print(...)  # ...`` lines say they print."""
    return re.findall(r"^print\(.*#.*?(torch\.Size\(\[[\d, ]*\]\))", code, re.MULTILINE)


@pytest.mark.integration
def test_readme_python_blocks_run(tmp_path: Path) -> None:
    blocks = readme_python_blocks((ROOT / "README.md").read_text(encoding="utf-8"))
    assert blocks, "README.md has no python block"
    script = tmp_path / "readme_blocks.py"
    script.write_text("\n".join(blocks), encoding="utf-8")
    proc = run_script(script, cwd=tmp_path)
    for shape in printed_shapes(script.read_text(encoding="utf-8")):
        assert shape in proc.stdout, f"the README says it prints {shape}:\n{proc.stdout}"
