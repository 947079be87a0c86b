"""The command line: listings, one coarse step, and one-line errors with exit code 2."""

from __future__ import annotations

import json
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
