"""End to end: `piezoctl design`, stage-by-stage runs, artifacts, exit codes, reproducibility."""

import json
import subprocess
import sys
from pathlib import Path

import pytest


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "piezoctl", *map(str, args)],
                          capture_output=True, text=True, timeout=600, cwd=cwd)


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    p = run("design", "specs/paper.yaml", "--out", out, "--json")
    return p, out


def test_design_exit_code_and_json_on_stdout(paper_run):
    p, out = paper_run
    assert p.returncode == 1, p.stderr  # the paper's problem (9) is infeasible: spec not met
    doc = json.loads(p.stdout)
    assert doc == json.loads((out / "results.json").read_text())
    for key in ("seed", "versions", "spec_hash", "meets_spec"):
        assert key in doc
    assert doc["meets_spec"] is False and "infeasible" in doc["meets_spec_reason"]
    assert set(doc["pid"]["params"]) == {"kp", "ki", "kd", "tau"}
    for key in ("worst_nugap", "params"):
        assert key in doc["shaping"]
    assert doc["hinf"]["gamma"] > 1
    for d in ("pid", "hinf"):
        assert doc["verify"][d]["worst_settling_time"] > 0
        assert "worst_overshoot" in doc["verify"][d]
    assert doc["pid"]["feasible"] is False and doc["pid"]["structural_reason"]


def test_design_writes_every_output_atomically(paper_run):
    _, out = paper_run
    names = {f.name for f in out.iterdir()}
    for f in ("nugap.json", "shaping.json", "pid.json", "hinf.json", "verify.json",
              "results.json", "step_pid.csv", "step_hinf.csv", "chordal_worst.csv",
              "hka_shape.csv", "hka_pid.csv", "step_pid.png", "step_pid.svg", "step_hinf.png",
              "bode_shaped.svg", "chordal_worst.png", "hka_convergence.png"):
        assert f in names, f
    assert not [n for n in names if n.startswith(".")]  # no temporary files left behind
    header = (out / "step_pid.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["time_s", "nominal", "central"] and len(header) == 2 + 1 + 8 + 20
    doc = json.loads((out / "results.json").read_text())
    assert sorted(doc["files"]) == sorted(names)


def test_stage_by_stage_matches_design(paper_run, tmp_path):
    _, out_design = paper_run
    out = tmp_path / "stages"
    # a stage exits 1 when its own result does not meet the spec, as design does: the paper's
    # problem (9) is infeasible (pid), and so its verification fails (verify)
    for stage, code in (("nugap", 0), ("shape", 0), ("pid", 1), ("hinf", 0), ("verify", 1)):
        p = run(stage, "specs/paper.yaml", "--out", out, "--json")
        assert p.returncode == code, (stage, p.stderr)
        json.loads(p.stdout)
    for f in ("shaping.json", "pid.json", "verify.json"):
        a = json.loads((out / f).read_text())
        b = json.loads((out_design / f).read_text())
        assert a == b, f  # same spec, same seed: identical numbers


def test_upstream_missing_or_stale_is_an_input_error(tmp_path):
    out = tmp_path / "x"
    p = run("verify", "specs/paper.yaml", "--out", out)
    assert p.returncode == 2 and "pid.json" in p.stderr and "not found" in p.stderr
    assert run("shape", "specs/paper.yaml", "--out", out).returncode == 0
    p = run("pid", "specs/paper.yaml", "--out", out, "--seed", "7")
    assert p.returncode == 1  # ran (margin bound given in the spec: shape not needed); infeasible
    p = run("verify", "specs/paper.yaml", "--out", out)
    assert p.returncode == 2 and "made with seed 7, this run uses seed 1" in p.stderr


def test_member_spec_meets_its_spec(tmp_path):
    p = run("design", "specs/member.yaml", "--out", tmp_path, "--no-plots", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["meets_spec"] is True and doc["shaping"] is None and doc["hinf"] is None
    assert doc["pid"]["b"] >= doc["pid"]["margin_bound"] == doc["nugap"]["worst_nugap"]


def test_bad_spec_exit_2_one_message(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path("specs/paper.yaml").read_text().replace("a1: [50, 65]",
                                                                "a1: [50, 65]\n    zz: [1, 2]"))
    p = run("design", bad)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "plant.parameters: bounds given for zz" in p.stderr


def test_interrupted_design_leaves_no_complete_looking_result(tmp_path, monkeypatch):
    from piezoctl import pipeline

    (tmp_path / "results.json").write_text('{"meets_spec": true}')  # an old, complete result

    def interrupted(ctx):
        raise KeyboardInterrupt

    monkeypatch.setitem(pipeline.STAGE_FUNCS, "pid", interrupted)
    monkeypatch.setattr(pipeline, "stage_pid", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_design("specs/member.yaml", out=tmp_path, quiet=True, plots=False)
    assert not (tmp_path / "results.json").exists()
    assert (tmp_path / "nugap.json").is_file()  # the stages that finished are kept
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]
