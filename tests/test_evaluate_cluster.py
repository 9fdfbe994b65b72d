"""``ssmp evaluate --scheduler``: the same jobs on a Dask cluster give the local pool's results."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from ssmp_tools.evaluate import EvaluationError, evaluate
from ssmp_tools.evaluate.cli import main

distributed = pytest.importorskip("distributed")


def _rows(path: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    payload = json.loads((path / "evaluation.json").read_text(encoding="utf-8"))
    return payload["runs"], payload["settings"]


def test_a_local_cluster_gives_what_the_process_pool_gives_for_the_same_seed(
    tmp_path: Path,
) -> None:
    kwargs: dict[str, Any] = {
        "sets": ["14"],
        "trajectories": ["circle"],
        "link": "direct",
        "seed": 5,
        "quick": True,
        "baseline": False,
        "calibrated_baseline": True,  # the calibrations go through the executor's map
        "progress": lambda fraction: None,
    }
    local = evaluate(None, tmp_path / "pool", workers=2, **kwargs)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = evaluate(None, tmp_path / "dask", scheduler=cluster.scheduler_address, **kwargs)
    pool_rows, pool_settings = _rows(tmp_path / "pool")
    dask_rows, dask_settings = _rows(tmp_path / "dask")
    # the recommended configuration, set 14, the calibrated baseline, set 14 + slip compensation
    assert len(pool_rows) == 4
    assert "factitious" in {r["controller"] for r in pool_rows}
    assert [r["report"] for r in dask_rows] == [r["report"] for r in pool_rows]
    assert dask_settings == pool_settings
    assert [r["report"] for r in remote.runs] == [r["report"] for r in local.runs]


def test_an_unreachable_scheduler_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("ssmp_tools.evaluate.cluster.CONNECT_TIMEOUT_S", 0.5)
    args = ["--out", str(tmp_path), "--sets", "14", "--link", "direct", "--quick"]
    assert main([*args, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ssmp evaluate: error: scheduler: cannot reach 'tcp://127.0.0.1:9'")
    assert "\n" not in err
    with pytest.raises(EvaluationError, match="scheduler: cannot reach"):
        evaluate(
            None, tmp_path, sets=["14"], link="direct", quick=True, scheduler="tcp://127.0.0.1:9"
        )
