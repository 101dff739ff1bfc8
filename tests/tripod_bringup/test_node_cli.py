"""tripod_runtime.node_cli: the bringup tools' options as the ROS parameters of their node."""
import pytest

from tripod_runtime.node_cli import play_argv, record_argv, split_ros_args, view_argv

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def test_ros_arguments_pass_through_after_the_tools_own():
    assert split_ros_args(["a", "--x", "--ros-args", "-r", "__ns:=/r"]) == \
        (["a", "--x"], ["--ros-args", "-r", "__ns:=/r"])
    assert split_ros_args(["a"]) == (["a"], [])


def test_record_options_become_the_recorders_parameters():
    argv = record_argv(["out.mcap", "--topics", "/imu", "/clock", "--run-info", "seed=3",
                        "--ros-args", "-r", "__ns:=/run1"])
    assert argv == ["tripod-record", "--ros-args", "-p", "output:=out.mcap",
                    "-p", "topics:=[/imu,/clock]", "-p", "run_info:=['seed=3']",
                    "-r", "__ns:=/run1"]


def test_record_recover_is_a_pair_and_no_output_is_refused():
    assert record_argv(["--recover", "cut.mcap", "fixed.mcap"]) == ("cut.mcap", "fixed.mcap")
    with pytest.raises(SystemExit) as exc:
        record_argv([])
    assert exc.value.code == 2  # argparse's usage error


def test_view_and_play_defaults():
    assert view_argv([], host="127.0.0.1", port=8765) == \
        ["tripod-view", "--ros-args", "-p", "host:=127.0.0.1", "-p", "port:=8765"]
    assert play_argv(["run.mcap", "--rate", "2", "--no-clock", "--remap", "/a:=/b"]) == \
        ["tripod-play", "--ros-args", "-p", "file:=run.mcap", "-p", "rate:=2.0",
         "-p", "clock:=false", "-p", "start_delay_s:=0.5", "-p", "remap:=['/a:=/b']"]
