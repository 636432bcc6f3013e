"""The record command line: typed key=value options, clear errors, no directory created on error."""

from __future__ import annotations

import pytest

from tau.teleop.record import RecordConfig, main, parse_pairs


def test_options_are_validated_with_clear_errors(tmp_path, capsys):
    out = tmp_path / "raw"
    cases = {
        "robott=sim": "did you mean 'robot'",
        "leader=joystick": "leader='joystick'",
        "episodes=3": "needs leader=scripted",
        "robot=franka": "give the task text",
        "latency=cameras/front": "name=value pairs",
        "control_hz=50": ">= 100 Hz",
    }
    for arg, message in cases.items():
        assert main([f"out={out}", arg]) == 2
        assert message in capsys.readouterr().err, arg
    assert not out.exists()  # nothing is created for a command that fails its checks


def test_view_false_with_the_enable_on_the_page_only_is_refused_at_start(tmp_path, capsys):
    """The deadman and the keyboard's keys live on the live page: without it the robot could never move."""
    out = tmp_path / "raw"
    cases = {
        ("leader=keyboard",): "view=false leaves no enable control (deadman=hold",
        ("leader=spacemouse",): "use view=true, or deadman=off (scripted leaders only)",
        ("leader=gello", "gello_calibration=cal.json", "deadman=toggle"): "deadman=toggle is held on the live page",
        ("leader=scripted", "deadman=hold"): "view=false leaves no enable control",
        ("leader=keyboard", "deadman=off"): "leader=keyboard no keys",
    }
    for args, message in cases.items():
        assert main([f"out={out}", "view=false", *args]) == 2, args
        assert message in capsys.readouterr().err, args
    assert not out.exists()  # refused before any device is opened or directory created


def test_hardware_without_its_package_fails_naming_the_install(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "franky", None)
    assert main([f"out={tmp_path / 'raw'}", "robot=franka", "franka_ip=172.16.0.2", "task=t"]) == 2
    assert 'pip install -e ".[franka]"' in capsys.readouterr().err


def test_pairs_and_deadman_resolution():
    assert parse_pairs("front=1,wrist=2", "realsense") == {"front": "1", "wrist": "2"}
    with pytest.raises(ValueError, match="name=value"):
        parse_pairs("front=1,front=2", "realsense")
    assert RecordConfig(out="x", leader="scripted").deadman_mode == "off"
    assert RecordConfig(out="x").deadman_mode == "hold"
    assert RecordConfig(out="x", deadman="toggle").deadman_mode == "toggle"
