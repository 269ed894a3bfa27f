import json
import subprocess
import sys

from app import __version__
from app.cli import main


def test_version_flag_prints_package_version(capsys):
    try:
        main(["--version"])
    except SystemExit as e:
        assert e.code == 0
    assert capsys.readouterr().out.strip() == f"pickpoint {__version__}"
    assert __version__ != "0.0.0+unknown", "package metadata missing: is pickpoint installed?"


def test_entry_point_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "bench" in out.stdout


def test_bench_ik_reports_figures(tmp_path, capsys):
    out = tmp_path / "ik.json"
    assert main(["bench", "ik", "-n", "20", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["poses"] == 20 and 0 < data["median_ms"] < 1000
    assert data["success_rate"] >= 0.9
