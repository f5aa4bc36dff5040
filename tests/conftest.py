"""Shared fixtures and markers of the bench's test suite.

Markers (registered here; pytest runs with --strict-markers):
- ``slow``: takes more than about 5 s;
- ``ros``: starts ROS 2 processes or an rclpy context;
- ``e2e``: runs the whole SIL graph through scripts/run_sil.sh or scripts/sil.py.

The inner loop is ``scripts/test.sh -m "not slow and not e2e"``; CI runs everything.

ROS isolation: ``ros_env`` reserves a ROS_DOMAIN_ID with domain_coordinator
(the reservation holds a local port, so parallel pytest processes never get
the same id) and returns an environment for child processes with that id,
localhost-only discovery and Fast DDS. ``ros_env_factory`` reserves more ids
in the same test. ``ros_processes`` starts child processes and stops each by
PID when the test ends, whatever its outcome.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest
from domain_coordinator import domain_id

from rosproc import RosProcess, make_ros_env, start_python, stop

REPO_ROOT = Path(__file__).resolve().parent.parent


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "slow: takes more than about 5 s (left out of the inner loop)"
    )
    config.addinivalue_line(
        "markers", "ros: starts ROS 2 processes or an rclpy context (DDS middleware)"
    )
    config.addinivalue_line(
        "markers", "e2e: runs the whole SIL graph end to end (scripts/run_sil.sh, sil.py)"
    )


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture
def ros_env_factory() -> Iterator[Callable[[], dict[str, str]]]:
    """A callable that reserves one more ROS domain per call and returns its env.

    Every reservation is released when the test ends.
    """
    with contextlib.ExitStack() as stack:

        def reserve() -> dict[str, str]:
            return make_ros_env(stack.enter_context(domain_id()))

        yield reserve


@pytest.fixture
def ros_env(ros_env_factory: Callable[[], dict[str, str]]) -> dict[str, str]:
    """Environment for child processes on a domain reserved for this test alone."""
    return ros_env_factory()


@pytest.fixture
def ros_processes() -> Iterator[Callable[..., RosProcess]]:
    """``start(args, env, cwd=None)``: start a python child; all are stopped at teardown."""
    started: list[RosProcess] = []

    def start(
        args: Sequence[str | Path], env: dict[str, str], cwd: Path | None = None
    ) -> RosProcess:
        proc = start_python(args, env, cwd=cwd)
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        stop(proc)
