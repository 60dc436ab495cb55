"""The configuration that ``mrta run``'s role server warms is the one the run reads, flag for flag."""

import pytest

from comms import cli
from comms.flags import config_from, run_config


@pytest.mark.parametrize("argv", [[], ["--pol", "edd"], ["--poli=edd", "--dep", "10"], ["--reference-c"],
                                  ["--logs", "/tmp/x", "--policy", "hungarian", "--json", "--round-timeout", "3"],
                                  ["--welfare", "at-least-one", "--depots", "10", "--drones", "100"]])
def test_the_run_configuration_is_the_commands(argv):
    assert run_config(argv) == config_from(cli.parser("run").parse_args(["run", *argv]))


@pytest.mark.parametrize("argv", [["--re"], ["--no-such-flag"], ["--depots", "zero"], ["stray"]])
def test_what_the_run_refuses_run_config_refuses(argv, capsys):
    with pytest.raises(SystemExit):
        cli.parser("run").parse_args(["run", *argv])
    with pytest.raises(SystemExit):
        run_config(argv)
