import argparse
import json
import subprocess
import sys
import tempfile

import pytest

SIMULATE_KEYS = {"policy", "graph", "gamma", "depots", "drones", "trials", "ties", "frac_late_mean", "frac_late_sem",
                 "tasks_mean", "wasted_trips_mean", "step_time_mean_s", "ibr_rounds_mean"}


def mrta(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("policy", ["ibr", "edd", "hungarian"])
def test_simulate_json_has_the_contract_keys(policy):
    out = mrta("simulate", "--policy", policy, "--trials", "2", "--workers", "1", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert SIMULATE_KEYS <= data.keys()
    assert data["policy"] == policy and data["trials"] == 2 and data["gamma"] == 1
    assert 0.0 <= data["frac_late_mean"] <= 1.0 and data["tasks_mean"] > 23
    assert (data["ibr_rounds_mean"] is None) == (policy != "ibr")
    assert data["step_time_mean_s"] > 0


def test_the_tie_rule_is_a_setting_and_in_the_output(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('ties = "deadline"\n')
    data = json.loads(mrta("simulate", "--config", str(cfg), "--horizon", "30", "--json").stdout)
    assert data["ties"] == "deadline"
    data = json.loads(mrta("simulate", "--config", str(cfg), "--ties", "random", "--horizon", "30", "--json").stdout)
    assert data["ties"] == "random"
    cfg.write_text('ties = "nosuch"\n')
    out = mrta("simulate", "--config", str(cfg))
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and "ties" in out.stderr


def test_simulate_flags_override_the_config_file(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('policy = "edd"\ndrones = 10\ngraph = "ring"\n')
    data = json.loads(mrta("simulate", "--config", str(cfg), "--drones", "5", "--json").stdout)
    assert (data["policy"], data["drones"], data["graph"], data["gamma"]) == ("edd", 5, "ring", 5)


def test_human_output_is_a_short_table():
    out = mrta("simulate", "--horizon", "50", "--arrivals-until", "20")
    assert out.returncode == 0
    assert "fraction late" in out.stdout and "time per planning step" in out.stdout
    assert len(out.stdout.splitlines()) <= 8


@pytest.mark.parametrize("args,message", [
    (["simulate", "--policy", "greedy"], "unknown policy 'greedy'"),
    (["simulate", "--window", "-1"], "window"),
    (["simulate", "--drones", "0"], "drones"),
    (["simulate", "--graph", "tree"], "unknown graph"),
    (["simulate", "--graph", "gamma9"], "gamma9"),
    (["simulate", "--config", "/nonexistent.toml"], "does not exist"),
    (["graph", "--graph", "wheel"], "unknown graph"),
    (["simulate", "--ties", "nosuch"], "invalid choice"),
    (["compare", "--ties", "nosuch"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    out = mrta(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and message in out.stderr


def test_misspelt_toml_key_and_missing_hub_in_graph_file(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("dornes = 4\n")
    out = mrta("simulate", "--config", str(cfg))
    assert out.returncode == 2 and "unknown setting 'dornes'" in out.stderr
    edges = tmp_path / "g.txt"
    edges.write_text("1 2\n2 9\n")
    out = mrta("simulate", "--graph", str(edges))
    assert out.returncode == 2 and "hub 9 does not exist" in out.stderr


def test_graph_command():
    data = json.loads(mrta("graph", "--graph", "gamma3", "--depots", "5", "--json").stdout)
    assert data["gamma"] == 3 and [1, 2] not in data["edges"] and [3, 1] not in data["edges"]
    assert len(data["edges"]) == 18
    text = mrta("graph", "--graph", "star").stdout
    assert "gamma = 5" in text and "hub 2 observes 1" in text


def test_scoba_outside_the_complete_graph_is_one_line_and_exit_2():
    out = mrta("simulate", "--policy", "scoba", "--graph", "ring")
    assert out.returncode == 2 and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and "complete graph" in out.stderr


def test_acl_command_prints_a_router_config_and_writes_private_credentials(tmp_path):
    import stat

    out = mrta("acl", "--graph", "ring", "--depots", "5", "--run", "demo", "--credentials-dir", str(tmp_path / "c"))
    assert out.returncode == 0, out.stderr
    conf = json.loads(out.stdout)
    assert conf["access_control"]["default_permission"] == "deny"
    assert {s["id"] for s in conf["access_control"]["subjects"]} >= {"world", "recorder", "hub1", "hub5"}
    for f in (tmp_path / "c").iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp_path / "c").stat().st_mode) == 0o700


def test_docker_compose_names_every_role_with_explicit_endpoints():
    """Docker cannot run on this machine; what can be checked is that the file parses, that every
    role is a service built from one image, and that the commands are valid mrta invocations."""
    from pathlib import Path

    import yaml

    compose = yaml.safe_load((Path(__file__).parents[3] / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"setup", "router", "recorder", "world", *(f"hub{h}" for h in range(1, 6))} <= services.keys()
    assert len({s["image"] for s in services.values()}) == 1
    commands = {}
    for name, service in services.items():
        words = service["command"].replace('sh -c "', "").rstrip('"').split(">")[0].split()
        assert words[0] == "mrta"
        if name not in ("setup", "router"):
            assert "--connect tls/router:7447" in service["command"]
        commands[words[1]] = words[1:]
    for words in commands.values():  # every subcommand and flag used exists
        out = mrta(*words, "--help")
        assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("args,message", [
    (["--policies", "ibr,foo"], "unknown policy 'foo'"),
    (["--policies", "ibr,scoba", "--graph", "ring"], "complete graph"),
])
def test_compare_checks_every_configuration_before_any_trial(monkeypatch, capsys, args, message):
    import comms.local
    from comms import cli

    trials = []
    monkeypatch.setattr(comms.local, "run_trials", lambda *a, **k: trials.append(a))
    assert cli.main(["compare", *args]) == 2
    out = capsys.readouterr()
    assert trials == [] and out.out == ""
    assert len(out.err.strip().splitlines()) == 1 and message in out.err


def test_every_setting_is_a_flag_with_its_description_and_default():
    from agents.registry import Config
    from comms import cli

    help_text = " ".join(cli.parser()._subparsers._group_actions[0].choices["simulate"].format_help().split())
    tables = {"scoba"}  # a policy's parameters: a table of the configuration file
    flags = {"schedule": "graph-schedule"}  # a list of entries: a file of its own
    for name, field in Config.model_fields.items():
        assert field.description, f"setting {name} has no description"
        if name not in tables:
            assert f"--{flags.get(name, name.replace('_', '-'))}" in help_text
    assert "--p-new P_NEW probability of a new package per step (default 0.5)" in help_text
    assert "--depots {5,6,10} number of hubs (default 5)" in help_text


def test_flags_keep_their_types_and_meaning():
    from comms import cli
    from comms.flags import config_from

    p = cli.parser()
    args = p.parse_args(["simulate", "--p-new", "1", "--undirected", "--planner-spread", "half-width",
                         "--depots", "10", "--init", "3"])
    config = config_from(args)
    assert (config.p_new, config.undirected, config.planner.value, config.depots, config.initial_packages) == (
        1.0, True, "half-width", 10, 3)
    assert config_from(p.parse_args(["simulate"])).undirected is False
    hub = p.parse_args(["hub", "--hub", "1", "--run", "r", "--sim-config", "c.toml"])
    assert hub.config == "c.toml"


def test_the_command_table_names_every_command_and_its_group():
    from comms import cli

    full = cli.parser()
    choices = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert set(choices) == set(cli.COMMANDS)
    for name, group in cli.COMMANDS.items():
        alone = cli.parser(name)
        sub = next(a for a in alone._actions if isinstance(a, argparse._SubParsersAction))
        assert list(sub.choices) == [name], group


HEAVY = ["scipy", "cryptography", "matplotlib", "foxglove", "comms.cli.episodes", "comms.cli.experiments", "comms.deploy.deployment",
         "mcap"]


def _imported(*args: str, until: str | None = None) -> set[str]:
    """The modules a command's process imported (python -X importtime), until it printed ``until``
    (then it is stopped) or ended."""
    # stderr to a file: a pipe nobody reads before ``until`` holds 64 KiB, and a role's imports print more
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen([sys.executable, "-X", "importtime", "-m", "comms.cli", *args],
                                stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            if until is not None:
                assert proc.stdout.readline().startswith(until)
                proc.kill()  # what it imported is on stderr already; how it stops is tested elsewhere
            proc.communicate(timeout=60)
        finally:
            proc.kill()
        err.seek(0)
        return {line.split("|")[-1].strip() for line in err if line.startswith("import time:")}


@pytest.mark.parametrize("role,args,absent", [
    ("router", ["--listen", "tcp/127.0.0.1:0"], ["agents", "world", "numpy", "networkx", "pydantic", *HEAVY]),
    ("hub", ["--hub", "1"], HEAVY),
    ("world", [], HEAVY),
    ("record", ["--out", "never.mcap"], ["agents", *HEAVY[:-1]]),
])
def test_a_role_imports_only_what_it_uses(tmp_path, role, args, absent):
    """A role's process builds only its own parser and imports what the role uses: the router not even
    the model (what fails to connect, a closed port on loopback, has imported all it would use)."""
    if role == "router":
        loaded = _imported(role, *args, until="router: listening on")
    else:
        loaded = _imported(role, *args, "--run", "r", "--connect", "tcp/127.0.0.1:1")
    assert {"router": "comms.bus.router", "hub": "comms.bus.hub_node", "world": "comms.bus.world_node",
            "record": "comms.recording.recorder"}[role] in loaded
    assert not [m for m in loaded if any(m == a or m.startswith(a + ".") for a in absent)]


def test_a_recorder_that_is_up_has_loaded_no_numerical_code(tmp_path):
    """On its way to recording (not only on a failed connection, where the usage error loads the
    configuration): the wire's models without numpy, the model or the policies."""
    router = subprocess.Popen([sys.executable, "-m", "comms.cli", "router", "--listen", "tcp/127.0.0.1:0"],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        where = router.stdout.readline().split("listening on ")[1].split()[0]
        loaded = _imported("record", "--out", str(tmp_path / "r.mcap"), "--run", "r", "--connect", where,
                           until="recorder: writing")
    finally:
        router.kill()
        router.wait()
    assert "comms.recording.recorder" in loaded
    assert not [m for m in loaded if m.split(".")[0] in ("numpy", "agents", "scipy", "networkx", "cryptography")]


def test_run_reports_the_worlds_ticks_per_second(tmp_path):
    out = mrta("run", "--horizon", "20", "--arrivals-until", "10", "--trials", "1", "--json", "--logs", str(tmp_path),
               timeout=180)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["ticks_per_s"] == pytest.approx(20 / data["wall_time_per_trial_s"])
    human = mrta("run", "--horizon", "20", "--arrivals-until", "10", "--trials", "1", "--logs", str(tmp_path),
                 timeout=180)
    assert human.returncode == 0 and "ticks/s" in human.stdout
