"""The server process from the outside: ready line, taken ports, signals, drop-in rcssserver3d, settings."""

from __future__ import annotations

import signal
import socket
import sys
from pathlib import Path

import pytest
from conftest import start_server

from server.config import ConfigError, ServerSettings, load_settings, physics_settings


def test_ready_line_names_both_addresses(server_factory):
    sp = server_factory()
    assert sp.ready_line.startswith("gaitforge server listening: agents 127.0.0.1:")
    assert sp.agent_port > 0 and sp.monitor_port > 0 and sp.agent_port != sp.monitor_port
    assert "sync=off real-time=on" in sp.ready_line
    # Both ports accept connections.
    socket.create_connection((sp.host, sp.agent_port), timeout=5).close()
    socket.create_connection((sp.host, sp.monitor_port), timeout=5).close()


@pytest.mark.parametrize("which", ["--agent-port", "--monitor-port"])
def test_taken_port_is_a_clear_error_and_nonzero_exit(tmp_path, which):
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen(1)
        port = blocker.getsockname()[1]
        other = "--monitor-port" if which == "--agent-port" else "--agent-port"
        sp = start_server([which, str(port), other, "0"], tmp_path / "taken.log", default_ports=False,
                          expect_ready=False)
        try:
            rc = sp.proc.wait(60)
        finally:
            sp.stop(signal.SIGKILL)
    assert rc == 3
    assert f"127.0.0.1:{port}: the port is already in use" in sp.log_text()
    assert sp._stdout_lines.get(timeout=5) is None, "no ready line when binding failed"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_stop_the_server_cleanly(server_factory, sig):
    sp = server_factory("--sync", "--no-real-time")
    with sp.agent() as a:
        a.handshake(0, team="Sig")
        a.send("(syn)")
        assert sp.stop(sig) == 0
    log_text = sp.log_text()
    assert f"{signal.Signals(sig).name} received" in log_text
    assert "stopping after" in log_text and "Traceback" not in log_text


@pytest.mark.parametrize("mode", [[], ["--no-real-time"], ["--sync", "--no-real-time"]])
def test_sigterm_while_idle(server_factory, mode):
    """Idle servers block (free-running without robots, sync with nobody to wait for) and still stop."""
    sp = server_factory(*mode)
    socket.create_connection((sp.host, sp.agent_port), timeout=5).close()
    assert sp.stop(signal.SIGTERM) == 0
    assert "stopping after" in sp.log_text()


def test_dropin_rcssserver3d_name_selects_sync_without_real_time(server_factory, tmp_path):
    link = tmp_path / "rcssserver3d"
    link.symlink_to(Path(sys.executable).parent / "gaitforge-server")
    sp = server_factory("--agent-port", "0", "--server-port", "0", program=[str(link)], default_ports=False)
    assert "sync=on real-time=off" in sp.ready_line
    with sp.agent() as a:
        p = a.handshake(0, team="Drop")
        times = [a.exchange("(syn)").time_s for _ in range(5)]
        assert f"{times[-1] - times[0]:.2f}" == "0.08"
        assert p.gs["team"] == "left"


def test_profile_from_environment_and_env_ports(server_factory):
    env = {"GAITFORGE_SERVER_PROFILE": "rcssserver3d", "GAITFORGE_AGENT_PORT": "0", "GAITFORGE_MONITOR_PORT": "0"}
    sp = server_factory(env=env, default_ports=False)
    assert "sync=on real-time=off" in sp.ready_line
    # The training switches are on (mypos/myorien/ballpos in See), the gaitforge GT extension is not.
    with sp.agent() as a:
        a.handshake(0, team="Train")
        seen = [a.exchange("(syn)") for _ in range(6)]
    see_texts = [p.text for p in seen if "(See " in p.text]
    assert see_texts and all("(mypos " in t and "(myorien " in t and "(ballpos " in t for t in see_texts)
    assert all(p.ground_truth is None for p in seen)


def test_training_fields_off_by_default_on_by_flag_and_in_rcssserver3d_profile():
    assert load_settings([], env={}).training_fields is False
    assert load_settings(["--training-fields"], env={}).training_fields is True
    assert load_settings([], env={}, prog="rcssserver3d").training_fields is True


def test_bad_setting_exits_with_code_2(tmp_path):
    sp = start_server(["--physics", "substeps=0"], tmp_path / "bad.log", expect_ready=False)
    try:
        rc = sp.proc.wait(60)
    finally:
        sp.stop(signal.SIGKILL)
    assert rc == 2
    assert "substeps must be an integer >= 1" in sp.log_text()


# -- settings, in-process ------------------------------------------------------------------------


def test_defaults_are_simspark_defaults():
    s = load_settings([], env={})
    assert (s.host, s.agent_port, s.monitor_port) == ("127.0.0.1", 3100, 3200)
    assert (s.sync, s.real_time, s.world_mode, s.ground_truth) == (False, True, "shared", False)
    assert s.sync_timeout_s == 10.0


@pytest.mark.parametrize("prog", ["/usr/local/bin/rcssserver3d", "/tmp/shims/simspark"])
def test_rcssserver3d_and_simspark_names_get_the_drop_in_profile(prog):
    # FC Portugal's gyms start training servers as rcssserver3d and their test server as simspark, and
    # leave an evaluation agent idle for minutes: rcssserver3d waits for it, so the drop-in does too.
    s = load_settings(["--agent-port", "3300", "--server-port", "3400"], env={}, prog=prog)
    assert s.profile == "rcssserver3d"
    assert (s.sync, s.real_time, s.training_fields, s.sync_timeout_s) == (True, False, True, 0.0)
    assert load_settings(["--sync-timeout", "5"], env={}, prog=prog).sync_timeout_s == 5.0  # still settable


def test_precedence_profile_file_env_argv(tmp_path):
    cfg = tmp_path / "server.toml"
    cfg.write_text('agent_port = 4000\nmonitor_port = 4001\nseed = 3\nreal_time = true\n'
                   'world = "per-agent"\n[physics]\nsubsteps = 8\n')
    env = {"GAITFORGE_SERVER_CONFIG": str(cfg), "GAITFORGE_MONITOR_PORT": "5001", "GAITFORGE_SERVER_SEED": "9",
           "GAITFORGE_SERVER_PHYSICS": "solver_iterations=60"}
    s = load_settings(["--seed", "11"], env=env, prog="/usr/local/bin/rcssserver3d")
    assert s.profile == "rcssserver3d" and s.sync is True  # from the profile
    assert s.real_time is True  # the file beats the profile
    assert s.agent_port == 4000 and s.world_mode == "per-agent"  # file
    assert s.monitor_port == 5001  # env beats file
    assert s.seed == 11  # argv beats env
    ps = physics_settings(s)
    assert (ps.substeps, ps.solver_iterations) == (8, 60)  # physics overrides from file and env add up


def test_rcssserver3d_flags_and_physics_shorthands():
    s = load_settings(["--agent-port", "3300", "--server-port", "3400", "--substeps", "6", "--physics",
                       "solver_iterations=70", "--script-path", "x.rb"], env={})
    assert (s.agent_port, s.monitor_port) == (3300, 3400)
    ps = physics_settings(s)
    assert (ps.substeps, ps.solver_iterations) == (6, 70)


def test_physics_preset_simspark_in_the_rcssserver3d_profile_and_overridable():
    assert load_settings([], env={}).physics_preset == "gaitforge"
    dropin = physics_settings(load_settings(["--profile", "rcssserver3d"], env={}))
    assert dropin.contact_slip_mps_per_n == pytest.approx(5e-3) and not dropin.friction_anchor
    coulomb = physics_settings(load_settings(["--profile", "rcssserver3d", "--physics-preset", "gaitforge"], env={}))
    assert coulomb.contact_slip_mps_per_n == 0.0 and coulomb.friction_anchor
    # --physics overrides go on top of the preset, from the environment too
    s = load_settings(["--physics", "contact_slip_mps_per_n=1e-3"],
                      env={"GAITFORGE_SERVER_PHYSICS_PRESET": "simspark"})
    ps = physics_settings(s)
    assert ps.contact_slip_mps_per_n == pytest.approx(1e-3) and ps.robot_lateral_friction == 1000.0


@pytest.mark.parametrize("argv, env, message", [
    ([], {"GAITFORGE_SERVER_SYNC": "maybe"}, "bad value 'maybe' for sync from environment variable"),
    ([], {"GAITFORGE_AGENT_PORT": "x"}, "bad value 'x' for agent_port"),
    (["--agent-port", "70000"], {}, "agent_port must be in 0..65535"),
    (["--physics", "warp=9"], {}, "unknown physics setting 'warp'"),
    (["--physics", "substeps"], {}, "expected NAME=VALUE"),
    (["--sync-timeout", "-1"], {}, "sync_timeout_s must be a finite number >= 0"),
    ([], {"GAITFORGE_SERVER_PROFILE": "spl"}, "unknown profile 'spl'"),
    ([], {"GAITFORGE_SERVER_PHYSICS_PRESET": "ode"}, "physics_preset must be one of"),
    (["--physics", "solver=pgs", "--physics-preset", "simspark"], {}, "needs solver=dantzig"),
])
def test_bad_settings_name_the_setting(argv, env, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")):
        load_settings(argv, env=env)


def test_bad_config_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("agent_port = [\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_settings(["--config", str(bad)], env={})
    bad.write_text("warp_speed = 9\n")
    with pytest.raises(ConfigError, match="unknown setting 'warp_speed'"):
        load_settings(["--config", str(bad)], env={})
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_settings(["--config", str(tmp_path / "missing.toml")], env={})


def test_settings_dataclass_validates_itself():
    with pytest.raises(ConfigError):
        ServerSettings(world_mode="threads")
