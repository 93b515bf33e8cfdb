"""The API examples and the README's code run as written, from a folder outside the repository.

Each example runs as a script in a fresh interpreter whose working directory is a temporary
folder (an example must not depend on where it is started), and every ``examples/*.py`` is run
by some test (here, or the test of its feature). The README's ``python`` blocks run the same
way, concatenated in order into one script (the components block continues the quickstart), so
a README whose code drifts from the API fails here.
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


def run_script(
    path: Path, cwd: Path, *args: str, timeout: float = 900
) -> subprocess.CompletedProcess:
    """``python path *args`` in ``cwd`` with one torch thread; fails the test on a non-zero exit."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    env.pop("PYTHONPATH", None)  # the installed package, not the test session's path
    proc = subprocess.run(
        [sys.executable, str(path), *args],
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


def printed_shapes(code: str) -> list[str]:
    """The ``torch.Size([...])`` a block's ``print(...)  # ...`` lines say they print."""
    return re.findall(r"^print\(.*#.*?(torch\.Size\(\[[\d, ]*\]\))", code, re.MULTILINE)


def finite_numbers(line: str) -> dict[str, float]:
    """The ``'key': value`` pairs of a printed dict."""
    return {k: float(v) for k, v in re.findall(r"'([\w/]+)': ([-+\w.]+)", line)}


def check_compose_modules(stdout: str) -> None:
    """The demo's last line is the SAC update's losses: numbers, and finite."""
    last = stdout.strip().splitlines()[-1]
    assert last.startswith("one SAC update"), stdout
    losses = finite_numbers(last)
    assert {"loss/actor", "loss/qvalue"} <= losses.keys(), last
    assert all(math.isfinite(v) for v in losses.values()), last


def check_oscar_td3(stdout: str) -> None:
    """TD3 made the updates asked for, with finite losses, and the policy played a real episode."""
    updates = re.search(r"^(\d+) TD3 updates on imagined batches: (.*)$", stdout, re.MULTILINE)
    assert updates and int(updates.group(1)) > 0, stdout
    assert all(math.isfinite(v) for v in finite_numbers(updates.group(2)).values()), stdout
    evaluation = re.search(r"real evaluation episode: return (\S+) in (\d+) steps", stdout)
    assert evaluation and math.isfinite(float(evaluation.group(1))), stdout
    assert 1 <= int(evaluation.group(2)) <= 999, stdout


#: the examples this file runs: their arguments and what their output must show. An example
#: that another test runs (``own_system``: tests/test_own_system.py) is not run twice.
RUN_HERE = {
    "compose_modules": ((), check_compose_modules),
    "oscar_td3": (("100",), check_oscar_td3),  # 100 imagined steps, not the default 300
}


def test_readme_python_blocks_and_printed_shapes_are_found() -> None:
    blocks = readme_python_blocks("a\n```python\nx = 1\n```\n```bash\nls\n```\n```python\ny\n```\n")
    assert blocks == ["x = 1\n", "y\n"]
    code = "print(a.shape)  # [b]: torch.Size([4, 2])\nprint(b)  # torch.Size([3])\n"
    code += "b  # torch.Size([1])\n"
    assert printed_shapes(code) == ["torch.Size([4, 2])", "torch.Size([3])"]


def test_every_example_is_run_by_a_test() -> None:
    others = "\n".join(
        p.read_text(encoding="utf-8")
        for p in (ROOT / "tests").glob("test_*.py")
        if p.name != Path(__file__).name
    )
    assert EXAMPLES, "examples/ holds no example"
    for path in EXAMPLES:
        assert path.stem in RUN_HERE or f'"{path.name}"' in others, f"no test runs {path.name}"


@pytest.mark.integration
@pytest.mark.parametrize("name", sorted(RUN_HERE))
def test_example_runs_from_another_folder(name: str, tmp_path: Path) -> None:
    args, check = RUN_HERE[name]
    proc = run_script(ROOT / "examples" / f"{name}.py", tmp_path, *args)
    check(proc.stdout)


@pytest.mark.integration
def test_readme_python_blocks_run(tmp_path: Path) -> None:
    blocks = readme_python_blocks((ROOT / "README.md").read_text(encoding="utf-8"))
    assert blocks, "README.md has no python block"
    script = tmp_path / "readme_blocks.py"
    script.write_text("\n".join(blocks), encoding="utf-8")
    proc = run_script(script, cwd=tmp_path)
    for shape in printed_shapes(script.read_text(encoding="utf-8")):
        assert shape in proc.stdout, f"the README says it prints {shape}:\n{proc.stdout}"
