"""The command line: listings, one coarse step, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from coarseframe.cli import main


def test_plugins_lists_both_models_with_their_distributions(capsys):
    assert main(["plugins", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)["components"]}
    assert rows["no-oxidation-kmc"]["distribution"] == "coarseframe-no-oxidation-kmc"
    assert rows["no-oxidation-ode"]["kind"] == "timestepper"
    assert main(["plugins"]) == 0
    assert "coarseframe-no-oxidation-ode" in capsys.readouterr().out


def test_step_json_is_reproducible(capsys):
    args = ["step", "no-oxidation-kmc", "--x", "0.49", "--p", "3.96", "--set", "sites=2000",
            "--set", "realizations=10", "--seed", "4", "--json"]
    outputs = []
    for _ in range(2):
        assert main(args) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    assert outputs[0]["mean"] == outputs[1]["mean"]
    assert outputs[0]["realizations"] == 10 and outputs[0]["stderr"][0] > 0


def test_step_json_is_strict_even_with_unknown_stderr(capsys):
    """One realization of a stochastic model: stderr unknown, null in the JSON (not NaN)."""
    assert main(["step", "no-oxidation-kmc", "--x", "0.5", "--set", "sites=100", "--set",
                 "realizations=1", "--seed", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stderr"] == [None]


def test_step_human_output(capsys):
    assert main(["step", "no-oxidation-ode", "--x", "0.5", "--p", "3.96"]) == 0
    assert "theta = 0.5 ± 0" in capsys.readouterr().out


@pytest.mark.parametrize(("args", "message"), [
    (["step", "nope", "--x", "0.3"], "no timestepper named 'nope'; available:"),
    (["step", "no-oxidation-kmc", "--x", "1.2"], "theta = 1.2 is outside the accepted range"),
    (["step", "no-oxidation-kmc", "--x", "0.3", "--set", "sites=0"], "sites = 0"),
    (["step", "no-oxidation-kmc", "--x", "0.3", "--set", "realizations=0"], "realizations = 0"),
    (["step", "no-oxidation-ode", "--x", "0.3", "--set", "T=-1"], "T = -1"),
    (["step", "no-oxidation-ode", "--x", "0.3", "--set", "alpha=-2"], "alpha = -2"),
    (["step", "no-oxidation-ode", "--x", "0.3", "--set", "bogus=1"], "no parameter 'bogus'"),
    (["step", "no-oxidation-ode", "--x", "0.3", "--set", "gamma"], "--set expects name=value"),
])
def test_user_mistakes_are_one_line_with_exit_code_2(capsys, args, message):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_installed_command_prints_no_traceback():
    result = subprocess.run([sys.executable, "-m", "coarseframe", "step", "no-oxidation-kmc",
                             "--x", "-0.1"], capture_output=True, text=True, check=False)
    assert result.returncode == 2
    assert result.stderr.startswith("coarseframe: error: theta = -0.1 is outside")
    assert "Traceback" not in result.stderr


def test_trace_writes_log_json_and_figures(tmp_path, capsys):
    out, branch_json = tmp_path / "run.mcap", tmp_path / "branch.json"
    diagram, eigen = tmp_path / "diagram.png", tmp_path / "eig.png"
    assert main(["trace", "no-oxidation-ode", "--seed", "1", "--out", str(out), "--json",
                 str(branch_json), "--plot", str(diagram), "--plot-eigenvalues", str(eigen),
                 "--continuator", "newton"]) == 0
    err = capsys.readouterr().err
    assert "2 fold(s)" in err and "fold: kr = 26.0204" in err and "fold: kr = 3.95959" in err
    data = json.loads(branch_json.read_text())
    assert data["model"] == "no-oxidation-ode" and data["parameter"] == "kr"
    assert data["stop_reason"] == "p_range" and len(data["special_points"]) == 2
    assert out.stat().st_size > 0 and diagram.stat().st_size > 0 and eigen.stat().st_size > 0


def test_trace_reports_the_events_a_model_counts(tmp_path, capsys):
    """The KMC counts its events: the progress lines, the summary and ``show`` say how many."""
    log = str(tmp_path / "k.mcap")
    assert main(["trace", "no-oxidation-kmc", "--seed", "1", "--out", log, "--set",
                 "sites=2000", "--set", "realizations=4", "--option", "max_points=3",
                 "--executor", "serial"]) == 0
    err = capsys.readouterr().err
    assert re.search(r"point +3: .* realization-runs, [0-9.e+]+ events\)", err), err
    total = re.search(r"coarse steps after the start \(\d+ realization-runs of T = 0\.5, "
                      r"([0-9.e+]+) simulated events\)", err)
    assert total, err
    assert main(["show", log]) == 0
    assert f", {total.group(1)} simulated events" in capsys.readouterr().out


def test_trace_bad_options_are_one_line_errors(tmp_path, capsys):
    for args, message in [
        (["--p-range", "5", "1"], "p_range = (5.0, 1.0) must have lo < hi"),
        (["--option", "bogus=1"], "has no parameter 'bogus'"),
        (["--option", "p_range=abc"], "p_range must be two numbers lo,hi; got 'abc'"),
        (["--continuator", "magic"], "no continuator named 'magic'"),
    ]:
        assert main(["trace", "no-oxidation-ode", "--out", str(tmp_path / "x.mcap"),
                     *args]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err


def test_point_reproduces_the_fig3_step_on_the_ode(capsys):
    assert main(["point", "no-oxidation-ode", "--from", "0.4657,3.985", "--to", "0.4920,3.9617",
                 "--step", "0.025", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["settled"] and result["x"][0] == pytest.approx(0.5157, abs=5e-4)
    assert result["a"] == pytest.approx([1.052]) and result["beta"] == pytest.approx(-0.932)
    assert len(result["transient"]) == result["iterations"]


def test_estimate_prints_a_b_and_eigenvalues(capsys, ode):
    assert main(["estimate", "no-oxidation-ode", "--x", "0.5", "--p", "3.96", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    A, B = ode.linearization(0.5, 3.96)
    assert result["linearization"]["A"][0][0] == pytest.approx(A, abs=1e-6)
    assert result["linearization"]["B"][0] == pytest.approx(B, abs=1e-6)
    assert result["eigenvalues"] == [pytest.approx([A, 0.0], abs=1e-6)]
    assert main(["estimate", "no-oxidation-ode", "--x", "0.5", "--points", "0"]) == 2
    assert "points = 0 is outside the accepted range [1, 50]" in capsys.readouterr().err
    assert main(["estimate", "no-oxidation-ode", "--x", "0.5", "--p", "3.96"]) == 0
    assert "mu   =" in capsys.readouterr().out


def test_repeated_warnings_are_shown_once(tmp_path):
    """A small KMC on its upper branch: the rare-event warning for B comes at many points."""
    result = subprocess.run(
        [sys.executable, "-m", "coarseframe", "trace", "no-oxidation-kmc", "--set", "sites=2000",
         "--set", "realizations=20", "--seed", "1", "--option", "max_points=6", "--quiet",
         "--out", str(tmp_path / "run.mcap")], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert len([line for line in result.stderr.splitlines() if "respond" in line]) == 1
    assert "repeated warning(s) not shown; -v shows all" in result.stderr


def test_trace_start_options(tmp_path, capsys):
    out = str(tmp_path / "run.mcap")
    assert main(["trace", "no-oxidation-ode", "--from", "0.4657,3.985", "--to", "0.4920,3.9617",
                 "--continuator", "newton", "--out", out, "--quiet"]) == 0
    assert "2 fold(s)" in capsys.readouterr().err
    for args, message in [(["--from", "0.4,4"], "--from and --to go together"),
                          (["--downward"], "--downward needs --p-start"),
                          (["--p-start", "3", "--from", "0.4,4", "--to", "0.5,4"],
                           "--p-start cannot be combined")]:
        assert main(["trace", "no-oxidation-ode", "--out", out, *args]) == 2
        assert message in capsys.readouterr().err


def test_progress_lines_summarize_many_variables():
    """A 100-variable profile fits one line: the first two, the last, the largest, the count."""
    import numpy as np

    from coarseframe.progress import summarize_state

    assert summarize_state(("theta",), np.array([0.49])) == "theta=0.49"
    names = tuple(f"u[{i}]" for i in range(1, 101))
    line = summarize_state(names, np.linspace(-2.0, 1.0, 100))
    assert line == "u[1]=-2 u[2]=-1.9697 ... u[100]=1 (max |x| = 2, 100 variables)"
