"""rig.toml: the shipped files validate, and every mistake is one clear line, exit 2."""

from __future__ import annotations

import copy
import string
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomlkit
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from conftest import ROOT
from rigd.cli import main
from rigd.config import RigConfig, load
from rigd.errors import ConfigError


@pytest.mark.parametrize("name", ["rig.toml", "sim.toml", "sim-tuned.toml", "sim-trajectory.toml"])
def test_shipped_configs_validate(name: str) -> None:
    """config/rig.toml and config/sim.toml load without errors."""
    cfg = load(ROOT / "config" / name)
    assert cfg.loop.rate_hz > 0


def test_rig_toml_states_the_defaults() -> None:
    """The annotated rig.toml says what the code's defaults are, with the real port."""
    cfg = load(ROOT / "config" / "rig.toml")
    defaults = RigConfig()
    for section in (
        "serial",
        "loop",
        "log",
        "calibration",
        "safety",
        "control",
        "landing",
        "service",
    ):
        assert getattr(cfg, section) == getattr(defaults, section), section
    assert cfg.serial.port == "/dev/ttyACM0"


def test_sim_toml_plant_is_the_seed_script() -> None:
    """sim.toml's plant matches the digest's script values (the code's defaults)."""
    cfg = load(ROOT / "config" / "sim.toml")
    assert cfg.sim.plant.model_dump() == pytest.approx(RigConfig().sim.plant.model_dump(), rel=1e-3)
    assert cfg.serial.port == "sim"
    # its [sim.imu] and [sim.timing] state the defaults too
    assert cfg.sim.imu == RigConfig().sim.imu and cfg.sim.timing == RigConfig().sim.timing


CASES = [
    ("[loop]\nrate_hz = 'fast'\n", "loop.rate_hz"),
    ("[loop]\nrate_hz = 5.0\n", "loop.rate_hz"),
    ("[serial]\nprot = 'x'\n", "serial.prot"),
    ("[control]\nsetpoint_deg = 200\n", "control.setpoint_deg"),
    ("[log]\ndir = ''\n", "log.dir"),
    ("[nope]\n", "nope"),
    (
        "[control]\nprofile = [{t_s = 2.0, setpoint_deg = 10.0},"
        " {t_s = 1.0, setpoint_deg = 20.0}]\n",
        "control",
    ),
    ("[control]\nprofile = [{t_s = 1.0, setpoint = 20.0}]\n", "control.profile[0]"),
]


@pytest.mark.parametrize(("text", "key"), CASES)
def test_mistakes_name_the_key(tmp_path: Path, text: str, key: str) -> None:
    """Wrong type, out of bounds, unknown key: the error names file and key."""
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load(p)
    assert exc.value.key.startswith(key)
    assert str(p) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_toml_syntax_error_has_the_line(tmp_path: Path) -> None:
    """A TOML syntax error reports the line it is on."""
    p = tmp_path / "bad.toml"
    p.write_text("[loop]\nrate_hz = 200\n[serial\n")
    with pytest.raises(ConfigError, match="line 3"):
        load(p)


def test_missing_file(tmp_path: Path) -> None:
    """A missing config file is a ConfigError, also a ValueError."""
    with pytest.raises(ValueError, match="no such file"):
        load(tmp_path / "absent.toml")


@pytest.mark.parametrize(
    ("text", "args", "key"),
    [
        ("[loop]\nrate_hz = -1\n", [], "loop.rate_hz"),
        ("[serial]\nport = '/nonexistent/tty'\n", [], "serial.port"),
        ("", ["--port", "/dev/null"], "serial.port"),
        ("", ["--port", "/"], "serial.port"),  # cannot be opened as a port: a directory
        ("", ["--duration", "-3"], "--duration"),
        ("[service]\nstate_dir = '/proc/rigd-none'\n", [], "service.state_dir"),
        ("[log]\ndir = '/proc/rigd-none'\n", ["--port", "sim"], "log.dir"),
        ("[serial]\nport = 'sim'\n", ["--ctl-socket", "/proc/rigd-none/s.sock"], "ctl.socket"),
    ],
)
def test_cli_bad_config_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, args: list[str], key: str
) -> None:
    """The daemon answers a bad config, a missing port or a non-tty port, a state,
    log or socket place it cannot use, with one line on stderr naming the key and
    exit status 2, never a traceback."""
    p = tmp_path / "rig.toml"
    p.write_text(text)
    log_dir = [] if "dir = " in text else ["--log-dir", str(tmp_path / "logs")]
    code = main(["--config", str(p), *log_dir, *args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert key in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "logs").exists() or not list((tmp_path / "logs").iterdir())


def test_python_dash_m_rigd_reports_config_errors(tmp_path: Path) -> None:
    """`python -m rigd` is the same entry point, with the same exit status."""
    p = tmp_path / "rig.toml"
    p.write_text("[loop]\nrate = 1\n")
    r = subprocess.run(
        [sys.executable, "-m", "rigd", "--config", str(p)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert "loop.rate" in r.stderr and "unknown key" in r.stderr


# -- any mistake, at random -----------------------------------------------------------


FUZZ = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
BASE = tomllib.loads((ROOT / "config" / "rig.toml").read_text())


def _leaves(table: dict[str, object], prefix: str = "") -> list[str]:
    out = []
    for key, value in table.items():
        path = f"{prefix}{key}"
        out += _leaves(value, path + ".") if isinstance(value, dict) else [path]
    return out


LEAVES = _leaves(BASE)
TABLES = [p for p in {leaf.rsplit(".", 1)[0] for leaf in LEAVES}]
WRONG = st.one_of(
    st.text(max_size=6),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.lists(st.integers(-5, 5), max_size=3),
    st.fixed_dictionaries({"x": st.integers(0, 3)}),
)
MUTATION = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(LEAVES), WRONG),
    st.tuples(
        st.just("add"),
        st.sampled_from(TABLES),
        st.text(string.ascii_lowercase + "_", min_size=1, max_size=10),
    ),
)


def _apply(doc: dict[str, object], kind: str, where: str, value: object) -> str:
    """Apply one mutation to ``doc``; the dotted key it touched."""
    *tables, leaf = where.split(".") if kind == "set" else [*where.split("."), str(value)]
    node = doc
    for t in tables:
        node = node[t]  # type: ignore[assignment,index]
    node[leaf] = value if kind == "set" else 1  # type: ignore[index]
    return f"{'.'.join(tables)}.{leaf}"


def _is_field(table: str, name: str) -> bool:
    model: Any = RigConfig
    for t in table.split("."):
        model = getattr(model.model_fields.get(t), "annotation", None)
        if not hasattr(model, "model_fields"):
            return False
    return name in model.model_fields


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(MUTATION)
def test_any_mutation_is_valid_or_one_line_naming_file_and_key(
    tmp_path: Path, mutation: tuple[str, str, object]
) -> None:
    """A valid rig.toml with one value replaced by anything, or one unknown key
    added, either still validates or fails with exactly one ConfigError line that
    names the file and the key (or its table, for a rule across keys)."""
    # an "added" key that is a real one of its table (hypothesis drew [control] kd) is
    # not unknown: accepting it is right
    assume(not (mutation[0] == "add" and _is_field(mutation[1], str(mutation[2]))))
    doc = copy.deepcopy(BASE)
    key = _apply(doc, *mutation)
    p = tmp_path / "rig.toml"
    p.write_text(tomlkit.dumps(doc))
    try:
        load(p)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith(str(p))
        table = key.rsplit(".", 1)[0]
        assert exc.key.startswith(key) or exc.key == table, (exc.key, key)
    else:
        assert mutation[0] == "set", "an unknown key was accepted"


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.data())
def test_any_damage_to_the_text_is_valid_or_a_config_error(
    tmp_path: Path, data: st.DataObject
) -> None:
    """rig.toml with a random span deleted or random characters inserted: it loads,
    or it fails with one ConfigError line naming the file — never another exception."""
    text = (ROOT / "config" / "rig.toml").read_text()
    at = data.draw(st.integers(0, len(text)))
    cut = data.draw(st.integers(0, 40))
    junk = data.draw(st.text(alphabet="[]=\"'#.\n ab1", max_size=8))
    p = tmp_path / "rig.toml"
    p.write_text(text[:at] + junk + text[at + cut :])
    try:
        load(p)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(p))


def test_updating_a_nested_table_keeps_its_other_keys(tmp_path: Path) -> None:
    """A mapping in an update is a table's keys, set one by one: changing one key
    of [sim.imu] keeps the others and their comments (replacing the table put every
    other IMU setting back to its default, unseen: a bench's stands lost their own
    DLPF that way)."""
    from rigd.config.write import update_config

    toml = tmp_path / "rig.toml"
    toml.write_text(
        '[sim]\ndevice = "imu"\n\n[sim.imu]\ndlpf_hz = 20.0 # the board\'s\nfusion_kp = 1.5\n'
    )
    update_config(toml, {"sim": {"imu": {"radius_m": 0.0}, "seed": 3}}, "test")
    imu = load(toml).sim.imu
    assert (imu.radius_m, imu.dlpf_hz, imu.fusion_kp) == (0.0, 20.0, 1.5)
    assert load(toml).sim.seed == 3
    assert "# the board's" in toml.read_text()
