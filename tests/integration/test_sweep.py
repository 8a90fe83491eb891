"""`vchain sweep` end to end: a two-world sweep on the embedded cluster and on a separate `dask scheduler` with
two `dask worker`s gives the same files byte for byte; --resume runs nothing twice; a spec other than the one a
sweep was started with is refused."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from .conftest import vchain
from .test_dask_engine import DaskCluster, trial_files

pytestmark = pytest.mark.integration

SPEC = """name = "two-worlds"
experiments = ["initial"]
trials = 1
time_scale = 0.004
seed = 5

[calibration]
sim_hours = 0.02
repeats = 1
warmup_minutes = 0.2
margins = true
margin_repeats = 1

[grid]
"layout.kind" = ["block"]
"layout.corridor_width" = [1.7, 2.0]
"""


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "sweep.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def local(spec, tmp_path_factory) -> tuple[Path, str]:
    """The sweep on the embedded cluster, once for the tests below: its directory and its stdout."""
    out = tmp_path_factory.mktemp("local") / "out"
    done = vchain("sweep", spec, "--out", out, "--jobs", "2", timeout=300, check=True)
    return out, done.stdout


def sweep_files(out: Path) -> dict[str, bytes]:
    """Every trial's and calibration's files, and the scenarios, with the sweep's own directory written as OUT (a
    trial's spec names its paths); not the report, which names the command."""
    files = trial_files(out / "points")
    files.update({p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("scenario.toml")})
    for path in out.rglob("calibration.json"):   # its measurements; its settings say where and when it ran
        measured = {k: v for k, v in json.loads(path.read_text()).items() if k != "settings"}
        files[path.relative_to(out / "points").as_posix()] = json.dumps(measured, sort_keys=True).encode()
    return {name: data.replace(str(out).encode(), b"OUT") for name, data in files.items()}


def test_a_sweep_on_the_embedded_cluster_and_on_a_dask_cluster_gives_the_same_files(spec, local, tmp_path):
    local, stdout = local
    assert "report:" in stdout
    rows = list(csv.DictReader((local / "sweep.csv").open()))
    assert [r["layout.corridor_width"] for r in rows] == ["1.7", "2.0"]
    for row in rows:   # each world calibrated (c(1,2) measured) and its 6.1 judged
        assert float(row["c(1,2)"]) > 0
        assert row["6.1-a verdict"] != ""   # one trial: inconclusive, but judged
        assert row["6.2-a verdict"] == ""
        assert 0 <= float(row["3:3 % (initial)"]) + float(row["4:2 % (initial)"]) <= 100.0
        assert 0 <= int(row["margins as needed"]) <= 4 and "margin 2:3 low" in row   # the margins' trials ran
    assert (local / "sensitivity.md").read_text().count("| p0") == 4   # a row per world in both tables
    assert (local / "figures" / "claims.png").stat().st_size > 0

    logs = tmp_path / "logs"
    logs.mkdir()
    cluster = DaskCluster(logs)
    try:
        for name in ("w1", "w2"):
            cluster.add_worker(name)
        remote = tmp_path / "remote"
        vchain("sweep", spec, "--out", remote, "--scheduler", cluster.address, timeout=300, check=True)
    finally:
        cluster.close()
    assert sweep_files(remote) == sweep_files(local)
    assert len(sweep_files(local)) > 10


def test_resume_runs_nothing_twice_and_another_spec_is_refused(spec, local, tmp_path):
    out = local[0]   # trial specs name their directory, so a sweep resumes where it ran
    before = {p: p.stat().st_mtime_ns for p in out.rglob("result.json")}
    again = vchain("sweep", spec, "--out", out, "--jobs", "2", "--resume", timeout=300, check=True)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("result.json")} == before
    assert "report:" in again.stdout

    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("seed = 5", "seed = 6"))
    refused = vchain("sweep", other, "--out", out, "--resume", timeout=60)
    assert refused.returncode == 2
    assert len(refused.stderr.strip().splitlines()) == 1
    assert "sweep.toml differs" in refused.stderr


def test_a_bad_spec_is_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[grid]\n"layout.corridor_width" = [9.0]\n"layout.kind" = ["block"]\n')
    result = vchain("sweep", bad, "--out", tmp_path / "out", timeout=60)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "corridor_width" in result.stderr
    assert not (tmp_path / "out").exists()
