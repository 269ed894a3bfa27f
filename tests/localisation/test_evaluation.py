import json

import numpy as np
import pytest

from app.cli import main
from localisation.dataset import DatasetWriter, Sample, load_dataset
from localisation.evaluation import evaluate, report_markdown
from tests.fixtures.observations import dataset


@pytest.fixture
def data_dir(tmp_path):
    obs, g = dataset(40, 0)
    w = DatasetWriter(tmp_path / "data", {"scenario": "synthetic"})
    for o, gi in zip(obs, g, strict=True):
        w.add(Sample(o, gi, 0, (0.9, 0.8), (1.0, 0.4), 0.035))
    w.close()
    return tmp_path / "data"


def test_dataset_round_trips(data_dir):
    obs, g, meta = load_dataset(data_dir)
    orig, g0 = dataset(40, 0)
    assert len(obs) == 40 and meta["n_samples"] == 40 and meta["scenario"] == "synthetic"
    np.testing.assert_allclose(g, g0)
    np.testing.assert_allclose(obs[3].c_fix, orig[3].c_fix)
    np.testing.assert_allclose(obs[3].T_base_eih, orig[3].T_base_eih)
    np.testing.assert_allclose(obs[3].cloud("eih"), orig[3].cloud("eih"), atol=1e-6)


def test_evaluation_scores_and_orders_methods(data_dir):
    obs, g, _ = load_dataset(data_dir)
    res = evaluate(obs, g, methods=["eye_in_hand", "analytical", "lr", "dt"], splits=3)
    assert res["n_samples"] == 40 and res["splits"] == 3
    m = res["methods"]
    assert set(m) == {"eye_in_hand", "analytical", "lr", "dt"}
    for r in m.values():
        assert len(r["mae_mm"]) == 3 and r["med_mm"] >= 0 and r["med_mm_sd"] >= 0
    assert m["lr"]["med_mm"] < m["eye_in_hand"]["med_mm"]
    assert m["analytical"]["paper_med_mm"] == 14.25
    table = report_markdown(res)
    assert table.count("\n| ") == 5  # header + 4 methods


def test_evaluate_cli_writes_json_report_and_plot(data_dir, tmp_path):
    out = tmp_path / "res.json"
    rc = main(
        [
            "evaluate",
            "--data",
            str(data_dir),
            "--json",
            str(out),
            "--splits",
            "2",
            "--methods",
            "analytical,lr",
            "--report",
            str(tmp_path / "r.md"),
        ]
    )
    assert rc == 0
    res = json.loads(out.read_text())
    assert set(res["methods"]) == {"analytical", "lr"}
    assert out.with_suffix(".png").stat().st_size > 1000
    assert "| lr |" in (tmp_path / "r.md").read_text()


def test_evaluate_cli_refuses_bad_input(tmp_path, data_dir):
    assert (
        main(["evaluate", "--data", str(tmp_path / "none"), "--json", str(tmp_path / "o.json")])
        == 2
    )
    rc = main(
        [
            "evaluate",
            "--data",
            str(data_dir),
            "--json",
            str(tmp_path / "o.json"),
            "--methods",
            "magic",
        ]
    )
    assert rc == 2
    assert not (tmp_path / "o.json").exists()
