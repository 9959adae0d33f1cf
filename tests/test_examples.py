"""The runnable examples run (on reduced settings) and print what they promise."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_python_api_example_runs_from_any_folder(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "python_api.py"), "--episodes", "1",
                          "-o", str(tmp_path / "res")], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("certificate: togo-mlp")
    assert sum(line.startswith("task ") for line in lines) == 15  # test tasks 5..19
    assert lines[-1].startswith("test violation %: ")
    report = json.loads((tmp_path / "res" / "report.json").read_text())
    assert [t["index"] for t in report["tasks"]] == list(range(5, 20))
    assert (tmp_path / "res" / "counterexamples.parquet").is_file()
