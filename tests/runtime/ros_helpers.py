"""A ROS 1 master of the test session: ``roscore -p FREE_PORT`` on 127.0.0.1, stopped at exit.

rospy allows one node per process and reads ``ROS_MASTER_URI`` when the node starts, so one
master serves the whole test session (``ros_master`` is session-scoped). Without ROS (no
``roscore`` on PATH, or rospy not importable) the tests that need it skip with the reason;
``.ci/run`` installs the Debian packages, so CI always runs them.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time

import pytest

from foreco.runtime.net import free_tcp_port

ROS_PACKAGES = ("ros-core python3-rospy python3-sensor-msgs python3-trajectory-msgs "
                "python3-std-msgs")


def ros_env(port: int, home) -> dict:
    """Environment of a process that talks to the test master (loopback only)."""
    return {"ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_HOSTNAME": "127.0.0.1",
            "ROS_IP": "127.0.0.1", "ROS_HOME": str(home)}


@pytest.fixture(scope="session")
def ros_master(tmp_path_factory):
    """``(rospy, env)``: a running master, this process's environment pointed at it."""
    if shutil.which("roscore") is None:
        pytest.skip(f"ROS 1 is not installed (no roscore); apt-get install {ROS_PACKAGES}")
    from foreco.errors import ConfigError
    from foreco.runtime.ros1 import import_rospy

    try:
        rospy = import_rospy()
        import rosgraph
    except (ConfigError, ImportError) as exc:
        pytest.skip(f"rospy is not importable: {exc}")
    port = free_tcp_port()
    env = ros_env(port, tmp_path_factory.mktemp("ros_home"))
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    log = open(tmp_path_factory.mktemp("roscore") / "roscore.log", "w")
    core = subprocess.Popen(["roscore", "-p", str(port)], stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, **env}, start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while not rosgraph.is_master_online(env["ROS_MASTER_URI"]):
            if core.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"roscore did not start on port {port} (see {log.name})")
            time.sleep(0.05)
        from foreco.runtime.ros1 import ensure_node

        ensure_node(rospy, "foreco_tests")  # the tests' own publishers need this node too
        yield rospy, env
    finally:
        if rospy.core.is_initialized():
            rospy.signal_shutdown("tests done")
        try:
            os.killpg(core.pid, signal.SIGINT)
            core.wait(15)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(core.pid, signal.SIGKILL)
            core.wait(5)
        log.close()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


__all__ = ["ROS_PACKAGES", "ros_env", "ros_master"]
