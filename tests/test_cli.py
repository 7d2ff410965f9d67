"""The ``tiremu`` command: dispatcher, exit statuses, argument order, ``tiremu mu``,
``tiremu demo``, lazy imports."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tiremu.cli import SUBCOMMANDS, _build_parser, main, parse
from tiremu.common import exit_codes
from tiremu.common.blas import BLAS_THREADS, COUNT_VARIABLES, one_blas_thread
from tiremu.common.exit_codes import BUS_UNAVAILABLE, FAILED, NO_MATCH, OK, USAGE
from tiremu.common.version import __version__
from tiremu.dbc import reference_dbc_path
from tiremu.demo_command import _bus_argv
from tiremu.estimator import brush_forces
from tiremu.replay import unmatched
from tiremu.replay.bus_options import bus_settings


def _tiremu(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tiremu", *args], capture_output=True, text=True, timeout=60
    )


def test_version_and_help():
    r = _tiremu("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"tiremu {__version__}"
    r = _tiremu("--help")
    assert r.returncode == 0 and "mu" in r.stdout and "demo" in r.stdout


@pytest.mark.parametrize(
    "command", ["run", "check-config", "demo", "feed", "estimate", "mu", "sim", "tare"]
)
def test_every_subcommand_has_help(command):
    r = _tiremu(command, "--help")
    assert r.returncode == 0, r.stderr
    assert "usage: tiremu " + command in r.stdout


def test_subcommands_import_only_what_they_need():
    code = (
        "import sys; from tiremu.cli import main; main(['mu', '--fy', '-2000', '--fz', '4000', "
        "'--mz', '20', '--a', '0.0555']); "
        "print(sorted(m for m in ('can', 'cantools', 'scipy', 'mcap', 'matplotlib', 'sim') "
        "if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize(
    ("given", "used"),
    [
        ({}, "1"),
        ({BLAS_THREADS: ""}, "1"),
        ({BLAS_THREADS: "2"}, "2"),
        ({"OMP_NUM_THREADS": "3"}, None),
    ],
)
def test_the_command_asks_openblas_for_one_thread_unless_told(given, used):
    """tiremu.common.blas: set before numpy loads OpenBLAS; a count the user set in any
    variable OpenBLAS reads is kept."""
    env = {k: v for k, v in os.environ.items() if k not in COUNT_VARIABLES} | given
    code = (
        "import os, sys; from tiremu.cli import main; print('numpy' in sys.modules); "
        "main(['mu', '--fy', '-2000', '--fz', '4000', '--mz', '20', '--a', '0.0555']); "
        f"print('numpy' in sys.modules, os.environ.get({BLAS_THREADS!r}))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "False"  # the command has not loaded numpy before it asks
    assert lines[-1].split() == ["True", str(used)]


def test_a_process_with_numpy_loaded_is_left_as_it_is(monkeypatch):
    """main() called from Python after numpy loaded: setting the variable would change
    nothing here and leak into every child process."""
    monkeypatch.delenv(BLAS_THREADS, raising=False)
    environ: dict[str, str] = {}
    one_blas_thread(environ)
    assert environ == {}


def test_mu_single_point(capsys):
    f = brush_forces(0.05, 0.8, 4000.0, 0.0555, 1.2174e7)
    assert main(["mu", "--fy", str(f.fy), "--fz", "4000", "--mz", str(f.mz), "--a", "0.0555"]) == 0
    out = dict(line.split() for line in capsys.readouterr().out.splitlines())
    assert float(out["mu"]) == pytest.approx(0.8, abs=1e-8)
    assert out["status"] == "valid"


def test_mu_conventions_agree(capsys):
    """The same physical state in SAE axes (Fy, Fz, Mz negated) gives the same mu."""
    f = brush_forces(0.05, 0.8, 4000.0, 0.0555, 1.2174e7)
    main(
        [
            "mu",
            "--fy",
            str(-f.fy),
            "--fz",
            "-4000",
            "--mz",
            str(-f.mz),
            "--a",
            "0.0555",
            "--convention",
            "sae",
        ]
    )
    out = dict(line.split() for line in capsys.readouterr().out.splitlines())
    assert float(out["mu"]) == pytest.approx(0.8, abs=1e-8)


def test_mu_missing_argument_is_one_line_and_exit_2(capsys):
    assert main(["mu", "--fy", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing --fz, --mz, --a" in err[0]


def test_mu_csv(tmp_path):
    f = brush_forces([0.05, 0.2], 0.6, 4000.0, 0.0555, 1.2174e7)
    src = tmp_path / "in.csv"
    src.write_text(
        "time,Fy,Fz,Mz,a\n"
        f"0.0,{f.fy[0]},4000,{f.mz[0]},0.0555\n"
        f"0.1,{f.fy[1]},4000,{f.mz[1]},0.0555\n"
        "0.2,oops,4000,1,0.0555\n"
        "0.3,-1000,0,1,0.0555\n"
        "0.4,-300,4000,6,0.0555\n"
    )
    out = tmp_path / "out.csv"
    assert main(["mu", "--csv", str(src), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["time"] for r in rows] == ["0.0", "0.1", "0.2", "0.3", "0.4"]
    assert float(rows[0]["mu"]) == pytest.approx(0.6, abs=1e-8)
    assert [r["status"] for r in rows] == [
        "valid",
        "full_sliding",
        "invalid_input",
        "invalid_input",
        "low_excitation",
    ]
    assert rows[2]["mu"] == ""
    assert set(rows[0]) >= {"mu", "lambda", "x_pa", "status", "mu_std"}


def test_mu_csv_with_epsilon_uses_the_corrected_estimator(tmp_path):
    from tiremu.estimator.corrected import skewed_brush_forces

    f = skewed_brush_forces([0.05], 0.9, 4000.0, 0.0555, 1.2174e7, 0.2)
    src = tmp_path / "in.csv"
    src.write_text(
        f"Fy,Fz,Mz,a,epsilon\n{f.fy[0]},4000,{f.mz[0]},0.0555,0.2\n"
        f"{f.fy[0]},4000,{f.mz[0]},0.0555,\n"
    )
    out = tmp_path / "out.csv"
    assert main(["mu", "--csv", str(src), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert float(rows[0]["mu"]) == pytest.approx(0.9, abs=1e-6)
    assert abs(float(rows[1]["mu"]) - 0.9) > 0.01  # empty epsilon: eqs 1-4


def test_mu_csv_missing_column(tmp_path, capsys):
    src = tmp_path / "in.csv"
    src.write_text("Fy,Fz,a\n1,2,3\n")
    assert main(["mu", "--csv", str(src)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "in.csv: missing column(s) Mz" in err[0]


def test_mu_csv_missing_file(tmp_path, capsys):
    assert main(["mu", "--csv", str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv" in capsys.readouterr().err


def test_demo_brush_table(capsys):
    assert main(["demo", "--brush-table", "--samples", "200"]) == 0
    out = capsys.readouterr().out
    assert "low_excitation" in out and "valid" in out and "full_sliding" in out
    rows = [line.split() for line in out.splitlines() if line.split() and line.split()[0] == "3.00"]
    assert float(rows[0][5]) == pytest.approx(1.0, abs=1e-9)  # exact on the brush model


# -- exit statuses (tiremu.common.exit_codes; README, "Exit status") -------------------------------

NO_BUS = ["-i", "socketcan", "-c", "tiremu-none0"]  # no such interface, or no AF_CAN at all
GOOD = "(0.000000) vcan0 101#0011223344556677\n(0.010000) vcan0 201#00\n"
DAMAGED = GOOD + "(0.020000) vcan0 garbage\n"  # a malformed line after two good frames
FOREIGN = "(0.000000) vcan0 201#0011223344556677\n(0.010000) vcan0 202#00\n(0.02) vcan0 201#00\n"


@pytest.fixture
def logs(tmp_path, monkeypatch):
    """good.log, damaged.log (a bad third line) and foreign.log (IDs of no DBC message)."""
    for name, text in (("good", GOOD), ("damaged", DAMAGED), ("foreign", FOREIGN)):
        (tmp_path / f"{name}.log").write_text(text)
    monkeypatch.chdir(tmp_path)
    return tmp_path


# command line (LOG is replaced by the log), expected status, a text stderr must contain
EXIT_CASES = [
    (["feed", "-o", "out.log", "--duration", "0.1"], OK, ""),
    (["feed", "--speed", "0"], USAGE, "--speed must be > 0"),
    (["feed", "--duration", "0.1", *NO_BUS], BUS_UNAVAILABLE, "cannot open bus socketcan:"),
    (["replay", "good.log", "-i", "virtual", "-c", "x"], OK, "sent 2 frames"),
    (["replay", "damaged.log", "-i", "virtual", "-c", "x"], FAILED, "sent 2 frames"),
    (["replay", "none.log", "-i", "virtual"], USAGE, "none.log: no such file"),
    (["replay", "good.log", *NO_BUS], BUS_UNAVAILABLE, "cannot open bus socketcan:"),
    (["replay", "good.log", "can0=x", "-i", "virtual"], OK, "mapping(s) can0=x"),
    (["replay", "good.log", "can0=x", "-i", "virtual", "--strict"], NO_MATCH, "vcan0 (2 fr"),
    (["record", "-o", "out.mcap", "-i", "virtual", "--duration", "0.1"], OK, "0 frames"),
    (["record", "-o", "out.txt", "-i", "virtual"], USAGE, "must end in .mcap or .log"),
    (["record", "-o", "out.mcap", *NO_BUS], BUS_UNAVAILABLE, "cannot open bus socketcan:"),
    (["monitor", "--plain", "--log", "good.log"], OK, ""),
    (["monitor", "--plain", "--log", "damaged.log"], FAILED, "damaged.log: malformed"),
    (["monitor", "--plain", "--interval", "0"], USAGE, "must be > 0"),
    (["monitor", "--plain", "--duration", "0.1", *NO_BUS], BUS_UNAVAILABLE, "cannot open bus"),
    (["demo", *NO_BUS], BUS_UNAVAILABLE, "cannot open bus socketcan:tiremu-none0"),
    (["decode", "good.log", "--dbc", "reference", "-o", "o.csv"], OK, "decoded 1 of 2"),
    (["decode", "damaged.log", "--dbc", "reference", "-o", "o.csv"], FAILED, "line 3"),
    (["decode", "good.log", "--dbc", "none.dbc", "-o", "o.csv"], USAGE, "none.dbc"),
    (["decode", "foreign.log", "--dbc", "reference", "-o", "o.csv"], OK, "WFT_F_FL 0x100"),
    (["decode", "foreign.log", "--strict", "--dbc", "reference", "-o", "o.csv"], NO_MATCH, ""),
    (["estimate", "good.log", "-o", "o.csv"], OK, "SLIP_FR 0x121"),
    (["estimate", "damaged.log", "-o", "o.csv"], FAILED, "line 3"),
    (["estimate", "good.log", "-o", "o.txt"], USAGE, "unknown output format"),
    (["estimate", "foreign.log", "-o", "o.csv", "--strict"], NO_MATCH, "WFT_F_FR 0x101 on meas"),
    (["check-config", "none.toml"], USAGE, "none.toml"),
    (["run", "--config", "none.toml"], USAGE, "none.toml"),
]


@pytest.mark.parametrize(
    ("argv", "status", "text"),
    EXIT_CASES,
    ids=[f"{' '.join(argv)} -> {status}" for argv, status, _ in EXIT_CASES],
)
def test_every_command_has_the_documented_exit_status(logs, capsys, argv, status, text):
    assert main(argv) == status
    err = capsys.readouterr().err
    assert text in err
    if status in (USAGE, BUS_UNAVAILABLE):  # one line, no traceback
        errors = [line for line in err.splitlines() if ": error: " in line]
        assert len(errors) == 1 and "Traceback" not in err, err


def test_damaged_input_writes_what_came_before(logs, capsys):
    assert main(["decode", "damaged.log", "--dbc", "reference", "-o", "o.csv"]) == FAILED
    rows = list(csv.DictReader((logs / "o.csv").open()))
    assert {r["message"] for r in rows} == {"WFT_F_FR"} and len(rows) == 3  # Fx, Fy, Fz
    assert main(["estimate", "damaged.log", "-o", "e.csv"]) == FAILED
    assert (logs / "e.csv").is_file()


def test_the_no_match_warning_names_the_expected_and_the_frequent_ids(logs, capsys):
    assert main(["estimate", "foreign.log", "-o", "o.csv"]) == OK
    err = capsys.readouterr().err
    line = next(line for line in err.splitlines() if "warning" in line)
    for expected in ("WFT_F_FR 0x101", "WFT_M_FR 0x109", "SLIP_FR 0x121"):
        assert expected in line
    assert "PRES_FR" not in line  # optional: the nominal pressure stands in
    assert line.endswith("most frequent IDs: 0x201 (2 frames), 0x202 (1 frame)")


def test_the_lists_of_a_no_match_warning():
    counts = {(0x100 + i, False): 10 * i for i in range(1, 8)} | {(0x18FF0001, True): 1}
    assert unmatched.most_frequent(counts, 2) == "0x107 (70 frames), 0x106 (60 frames), and 6 more"
    assert unmatched.most_frequent({(0x18FF0001, True): 1}) == "0x18ff0001 (1 frame)"
    assert unmatched.most_frequent({}) == "none (no frames)"
    assert unmatched.channel_list({None: 5}) == "none named"
    channels = {"can1": 3, None: 9, "can0": 4}
    assert unmatched.channel_list(channels) == "can0 (4 frames), can1 (3 frames)"
    assert unmatched.unmatched_mappings({"can0": "x", "can1": "y"}, {"can1": 1}) == ["can0=x"]


def test_the_exit_statuses_are_documented_once_in_the_readme():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("### Exit status", 1)[1].split("\n#", 1)[0]
    for name, value in vars(exit_codes).items():
        if name.isupper():
            assert f"| {value} |" in section, name
    assert readme.count("### Exit status") == 1


# -- any order, --dbc reference -------------------------------------------------------------


def test_mappings_and_options_in_any_order():
    args, chosen = parse(["replay", "--speed", "2", "x.log", "-i", "virtual", "a=b", "c=d"])
    assert chosen is not None and chosen.name == "replay"
    assert (args.log, args.mapping, args.speed) == (Path("x.log"), ["a=b", "c=d"], 2.0)
    args, _ = parse(["estimate", "-o", "o.csv", "--strict", "x.log"])
    assert (args.log, args.strict) == (Path("x.log"), True)
    args, _ = parse(["sim", "sweep", "--help"][:2])  # nested subcommands: parsed as before
    assert args.command == "sim"


TARE_ARGS = ["x.log", "--wheel", "FR", "--from", "0", "--to", "1", "-o", "c.toml"]
DBC_ARGS = ["--dbc", "reference", "own.dbc"]


MINIMAL = {  # every subcommand but sim (which has its own) with its required arguments
    "run": [], "check-config": [], "demo": [], "feed": [], "estimate": ["x.log", "-o", "o.csv"],
    "batch": [], "replay": ["x.log"], "monitor": [], "record": ["-o", "o.mcap"],
    "recover": ["x.mcap"], "tare": TARE_ARGS, "decode": ["x.log", "--dbc", "x.dbc", "-o", "o.csv"],
    "check-axes": ["x.log"], "mu": ["--fy", "1", "--fz", "2", "--mz", "3", "--a", "0.05"],
}  # fmt: skip


def test_parsing_in_any_order_keeps_every_default():
    assert set(MINIMAL) | {"sim"} == {c.name for c in SUBCOMMANDS}
    for name, rest in MINIMAL.items():
        argv = [name, *rest]
        plain = _build_parser(argv)[0].parse_args(argv)
        assert vars(parse(argv)[0]) == vars(plain), name


@pytest.mark.parametrize(
    "argv",
    [
        ["decode", "x.log", *DBC_ARGS, "-o", "o.csv"],
        ["record", "-o", "o.mcap", *DBC_ARGS],
        ["tare", *TARE_ARGS, *DBC_ARGS],
    ],
    ids=lambda v: v[0],
)
def test_dbc_reference_on_the_command_line(argv):
    args, _ = parse(argv)
    assert [Path(p) for p in args.dbc] == [reference_dbc_path(), Path("own.dbc")]


def test_the_demo_hands_its_bus_options_to_the_feeder():
    """The demo's feeder (a ``tiremu feed`` process on a real bus) gets the same options."""
    bus = ["-i", "virtual", "-b", "500000", "--fd", "--data-bitrate", "2000000"]
    kwargs = ["--bus-kwargs", "receive_own_messages=True", "rx_queue_size=7"]
    demo, _ = parse(["demo", *bus, *kwargs, "--filter", "101:7FF"])
    feed, _ = parse(["feed", *_bus_argv(demo, "side")])
    want = {k: v for k, v in bus_settings(demo).items() if k != "can_filters"}
    assert bus_settings(feed) == {**want, "channel": "side"}


def test_record_retries_a_lost_bus_that_cannot_be_reopened_yet(tmp_path, monkeypatch, capsys):
    """A bus lost while recording is re-created with backoff: a failed reopen is a line
    on stderr, not the end of the recording (and not a traceback)."""
    import can

    from tiremu.daemon.bus import BusOpenError
    from tiremu.replay import record_cli

    class Lost(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="lost")

        def _recv_internal(self, timeout):
            raise can.CanError("the link went down")

        def send(self, msg, timeout=None):
            raise can.CanError("down")

    opened = []

    def open_bus(args):
        opened.append(len(opened))
        if len(opened) == 1:
            return Lost()
        if len(opened) == 2:
            raise BusOpenError("cannot open bus virtual:x: not yet")
        return can.Bus(interface="virtual", channel="x")

    monkeypatch.setattr(record_cli, "_open_bus", open_bus)
    out = tmp_path / "out.mcap"
    assert main(["record", "-o", str(out), "-i", "virtual", "-c", "x", "--duration", "0.5"]) == OK
    err = capsys.readouterr().err
    assert "receive error on virtual:x: the link went down" in err
    assert "cannot open bus virtual:x: not yet; retrying" in err
    assert len(opened) == 3 and out.is_file()
