"""The command line: one frame-range parser (Python slices), one-line errors with exit
code 2 on bad input for every subcommand, no global state touched, no torch for numpy work."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dpclite import kitti
from dpclite.__main__ import SUBCOMMANDS, main
from dpclite.cli import parse_frames
from dpclite.geometry.trajectory import resolve_frames


@pytest.mark.parametrize("text, expected", [("0:51", (0, 51)), (":51", (None, 51)), ("10:", (10, None)),
                                            (":", (None, None)), ("-20:", (-20, None)), (" 3 : 7 ", (3, 7)),
                                            ("-5:-1", (-5, -1)), ("-3:2", (-3, 2))])
def test_parse_frames_reads_python_slices(text, expected):
    assert parse_frames(text) == expected


@pytest.mark.parametrize("text", ["5:3", "3:3", "-2:-5", "x:3", "3", "1:2:3", "", "a:b", "1.5:3"])
def test_parse_frames_rejects_what_is_not_a_nonempty_slice(text):
    with pytest.raises(ValueError, match="--frames"):
        parse_frames(text)


@pytest.mark.parametrize("frames, n, expected", [(None, 51, (0, 51)), ((None, 51), 51, (0, 51)),
                                                 ((10, None), 51, (10, 51)), ((-20, None), 51, (31, 51)),
                                                 ((0, -1), 51, (0, 50)), ((5, 9), 10, (5, 9))])
def test_resolve_frames_matches_numpy_slicing(frames, n, expected):
    assert resolve_frames(frames, n) == expected
    a, b = expected
    np.testing.assert_array_equal(np.arange(n)[slice(*(frames or (None, None)))], np.arange(a, b))


@pytest.mark.parametrize("frames", [(0, 52), (51, None), (-52, None), (-3, 2), (40, -20)])
def test_resolve_frames_refuses_ranges_beyond_or_empty(frames):
    with pytest.raises(ValueError, match="frame"):
        resolve_frames(frames, 51, "sequence 06")


def _one_line_error(capsys, argv, *needles):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, (argv, err)
    assert err.count("\n") == 0 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def test_bad_input_is_one_line_and_exit_code_2(capsys, tmp_path):
    missing = tmp_path / "missing"
    _one_line_error(capsys, ["evaluate", "--gt", str(missing / "gt.txt"), "--est", str(missing / "e.txt")], "gt.txt")
    _one_line_error(capsys, ["vo", "--data", str(missing), "--sequence", "06", "--out", str(tmp_path / "o.txt")],
                    str(missing))
    _one_line_error(capsys, ["distort", "--data", str(missing), "--out", str(tmp_path / "d")], str(missing))
    _one_line_error(capsys, ["subsample", "--kitti", str(missing), "--out", str(tmp_path / "s")], str(missing))
    _one_line_error(capsys, ["simulate", "--out", str(tmp_path / "w"), "--replay", str(missing / "p.txt")], "p.txt")
    _one_line_error(capsys, ["course", "--only", "99", "--out", str(tmp_path / "b")], "99")
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    _one_line_error(capsys, ["evaluate", "--gt", str(bad), "--est", str(bad)], "bad.txt")


def test_frame_ranges_agree_across_subcommands(capsys, tmp_path, kitti_fake, rng):
    root = kitti_fake.make_dataset(tmp_path / "kitti", rng, seq="06", n=12, n_listed=12)
    poses = kitti.read_poses(root / "poses" / "06.txt")
    est = tmp_path / "est.txt"
    kitti.write_poses(est, np.linalg.inv(poses[2]) @ poses[2:7])
    assert main(["evaluate", "--gt", str(root / "poses" / "06.txt"), "--est", str(est), "--frames", "2:7"]) == 0
    capsys.readouterr()
    for argv in (["evaluate", "--gt", str(root / "poses" / "06.txt"), "--est", str(est)],
                 ["vo", "--data", str(root), "--sequence", "06", "--out", str(tmp_path / "o.txt")],
                 ["subsample", "--kitti", str(root), "--out", str(tmp_path / "s"), "--quiet"]):
        for frames in ("5:3", "x:3"):
            _one_line_error(capsys, argv + ["--frames", frames], "--frames")
        _one_line_error(capsys, argv + ["--frames", "0:99"], "frame")


def test_main_leaves_sys_argv_alone(capsys):
    before = list(sys.argv)
    main(["course", "--only", "99"])
    capsys.readouterr()
    assert sys.argv == before


@pytest.mark.parametrize("command", ["evaluate", "vo", "simulate", "distort", "subsample"])
def test_numpy_only_commands_do_not_import_torch(command):
    code = ("import sys\nfrom dpclite.__main__ import build_parser, main\n"
            f"build_parser([{command!r}])\n"
            "import dpclite.metrics, dpclite.kitti, dpclite.vo, dpclite.trajectory\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_short_module_names_are_the_same_modules():
    import dpclite.geometry.lie
    import dpclite.lie
    import dpclite.odometry.vo
    from dpclite import vo

    assert dpclite.lie is dpclite.geometry.lie and vo is dpclite.odometry.vo
    from dpclite.metrics import poses_from_relative
    from dpclite.trajectory import poses_from_relative as same

    assert poses_from_relative is same


def test_top_level_help_lists_every_subcommand(capsys):
    """``python -m dpclite --help`` (and no subcommand at all) print the list, even where a
    one-line help holds a percent sign (argparse formats help strings with ``%``)."""
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out, name
    assert "worst 1 % of" in out  # decompose's help, its percent sign printed as written
    assert main([]) == 2
    assert "decompose" in capsys.readouterr().out


@pytest.mark.parametrize("name", list(SUBCOMMANDS))
def test_every_subcommand_prints_its_help(capsys, name):
    assert main([name, "--help"]) == 0
    assert "usage: python -m dpclite " + name in capsys.readouterr().out
