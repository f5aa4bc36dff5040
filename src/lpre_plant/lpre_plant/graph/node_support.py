"""What every node of the graph shares: checked vector inputs, publishing, the
clock watchdog, the run-time parameters and the process around a node
(rclpy; the only ROS-facing helper).

Nodes stay thin: they declare parameters, turn them into the library's
settings, and translate topics with `VectorInput` / `publish_vector`. Every
node's `main()` is `run_node`, so all of them start, fail on a bad parameter
and stop the same way.
"""

from __future__ import annotations

import contextlib
import fnmatch
import gc
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import rclpy
import rclpy.clock
import yaml
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray

from lpre_plant.errors import ParameterError
from lpre_plant.graph import contract as itf
from lpre_plant.graph.admission import Admission, Cause, StampRule
from lpre_plant.graph.authentication import mac_label, message_code, run_key_from_env, sign
from lpre_plant.graph.input_pump import InputPump
from lpre_plant.graph.wire import encode_vector
from lpre_plant.model.faults import Faults
from lpre_plant.model.run_config import RunConfig, RunMode, parse_run_mode
from lpre_plant.model.sensors import SensorSpec

__all__ = ["VectorInput", "VectorPublisher", "node_key", "drop_counts", "drop_line",
           "publish_vector", "declare_run_config", "declare_run_mode",
           "ClockWatchdog", "vector_publisher", "WhenMatched", "declare_extra_subscribers",
           "spin_until", "run_node", "EXIT_OK", "EXIT_FAILED", "EXIT_BAD_PARAMETER",
           "EXIT_INTERRUPTED", "BAD_PARAMETER_ERRORS", "check_parameters"]

#: Exit codes of a node process (`run_node`).
EXIT_OK = 0
EXIT_FAILED = 1  # one of the node's `failures`; an unexpected exception exits 1 too
EXIT_BAD_PARAMETER = 2
EXIT_INTERRUPTED = 130  # SIGINT before the node's work was done (128 + SIGINT)

#: What a node raises while it reads its parameters when one is unusable: the
#: packages' parameter errors are ValueErrors, rclpy's a ParameterException.
BAD_PARAMETER_ERRORS: tuple[type[Exception], ...] = (ValueError, TypeError, ParameterException)


def node_key() -> bytes | None:
    """The run's key of this process (authentication.RUN_KEY_ENV; None: unkeyed), read once.

    A garbled key is a ParameterError, so `run_node` ends the node with one line, exit 2."""
    global _KEY_READ, _KEY
    if not _KEY_READ:
        _KEY, _KEY_READ = run_key_from_env(), True
    return _KEY


_KEY: bytes | None = None
_KEY_READ = False


def _inputs(node: Node) -> list[Any]:
    return node.__dict__.setdefault("_lpre_inputs", [])


class VectorInput:
    """A checked subscription: every message goes through an `Admission` (contract,
    owner's code when the node holds the run's key, stamp `rule`, physical range);
    a dropped one is logged once per cause and counted (`dropped`, `rejected`), a taken
    one kept as the last good value and passed to on_value."""

    def __init__(self, node: Node, topic: str,
                 on_value: Callable[[float, np.ndarray], None] | None = None,
                 latest_only: bool = False, rule: StampRule | None = None,
                 depth: int | None = None, names: tuple[str, ...] | None = None) -> None:
        """latest_only: keep only the newest message in the reader's queue
        (depth 1), for a node that samples its input on its own clock.
        rule: the stamps expected (admission.TickSequence / NonDecreasing).
        depth: the reader's queue depth instead of the contract's (a latched topic read
        with depth 1 lets a foreign publisher's latched sample hide the owner's).
        names: the run's element names where they differ from the contract's default (a
        period's angles: contract.period_angle_names)."""
        self.node, self.topic = node, topic
        self.names = itf.VECTOR_TOPICS[topic].names if names is None else names
        self.on_value = on_value
        self.admission = Admission(topic, node_key(), rule, names=self.names)
        self.t: float | None = None
        self.value: np.ndarray | None = None
        self.received = 0
        qos = itf.qos_for(topic).to_rclpy()
        if latest_only:
            qos.depth = 1
        elif depth is not None:
            qos.depth = depth
        _inputs(node).append(self)
        # raw: the serialized bytes, read by the admission (graph.wire: cheaper than
        # rclpy's message objects)
        self.sub = node.create_subscription(Float64MultiArray, topic, self.on_message, qos,
                                            raw=True)

    @property
    def rejected(self) -> int:
        """Messages dropped so far, all causes."""
        return sum(self.admission.dropped.values())

    def counts(self) -> dict[str, int]:
        return self.admission.counts()

    def on_message(self, msg: bytes | Float64MultiArray) -> None:
        """Check and take one message: its serialized bytes (what the subscription
        delivers) or a message object."""
        verdict = self.admission.admit(msg)
        if isinstance(verdict[0], Cause):
            cause, detail = verdict
            if self.admission.dropped[cause] == 1:
                self.node.get_logger().error(
                    f"dropped a message on {self.topic} ({cause.value}): {detail}; further "
                    f"drops of this cause are counted, not logged")
            return
        t, v = verdict
        self.t, self.value = t, v
        self.received += 1
        if self.on_value is not None:
            self.on_value(t, v)


def drop_counts(node: Node) -> dict[str, dict[str, int]]:
    """Every checked input's drops by cause, keyed by topic (only topics with drops)."""
    out: dict[str, dict[str, int]] = {}
    for entry in _inputs(node):
        counts = entry.counts()
        if counts:
            merged = out.setdefault(entry.topic, {})
            for cause, n in counts.items():
                merged[cause] = merged.get(cause, 0) + n
    return out


def drop_line(node: Node) -> str:
    """The final log line's counts: ``dropped N message(s) {JSON by topic and cause}``."""
    counts = drop_counts(node)
    total = sum(n for by_cause in counts.values() for n in by_cause.values())
    return f"dropped {total} message(s) {json.dumps(counts, sort_keys=True)}"


class VectorPublisher:
    """A node's publisher of one vector topic; signs what it publishes when the node
    holds the run's key (the code in the node's own name: authentication.sign).

    `publish_values` sends the serialized bytes (graph.wire), the same bytes as a
    signed message object sent by `publish`, at less CPU."""

    def __init__(self, node: Node, topic: str, names: tuple[str, ...] | None = None) -> None:
        self.topic = topic
        self.names = itf.VECTOR_TOPICS[topic].names if names is None else names
        self.owner = node.get_name()
        self.key = node_key()
        self.pub = node.create_publisher(Float64MultiArray, topic,
                                         itf.qos_for(topic).to_rclpy())

    def publish(self, msg: Float64MultiArray) -> None:
        if self.key is not None:
            sign(msg, self.topic, self.owner, self.key)
        self.pub.publish(msg)

    def publish_values(self, t: float, values: Sequence[float] | np.ndarray) -> None:
        """Pack (MessageError for a malformed vector: nothing is sent), sign, publish."""
        label, data = itf.packed_data(t, values, self.names)
        code = None if self.key is None else mac_label(
            self.owner, message_code(self.key, self.topic, self.owner, label, data))
        self.pub.publish(encode_vector(label, data, code))

    def get_subscription_count(self) -> int:
        return self.pub.get_subscription_count()

    def __getattr__(self, name: str) -> Any:  # the rest of rclpy's Publisher
        return getattr(self.pub, name)


class WhenMatched:
    """Calls `then()` once every (publisher, n) has at least n matched subscriptions.

    The graph gets ready from the plant backwards: a node subscribes to its
    input only after its outputs are heard (by the next node, and by the
    recorder when one runs: parameter `extra_subscribers`), so once the plant
    sees the controller listening to /lpre/state, every hop down to the plant
    is matched and no message of the first tick can be lost.
    """

    def __init__(self, node: Node, wants: Sequence[tuple[Any, int]],
                 then: Callable[[], None], period_s: float = 0.05) -> None:
        self.wants, self.then, self.done = list(wants), then, False
        self.timer = node.create_timer(period_s, self._check, clock=rclpy.clock.Clock())

    def _check(self) -> None:
        if not self.done and all(p.get_subscription_count() >= n for p, n in self.wants):
            self.done = True
            self.timer.cancel()
            self.then()


def declare_extra_subscribers(node: Node) -> int:
    """Listeners of every output besides the next node (1 when the recorder runs)."""
    return int(node.declare_parameter("extra_subscribers", 0).value)


def vector_publisher(node: Node, topic: str,
                     names: tuple[str, ...] | None = None) -> VectorPublisher:
    """The node's publisher of a vector topic (signing when keyed); `names` where the
    run's element names differ from the contract's default (VectorPublisher)."""
    return VectorPublisher(node, topic, names)


def publish_vector(pub, t: float, values: Sequence[float] | np.ndarray, topic: str) -> None:
    """Pack and publish (a `VectorPublisher` signs it when the node holds the key and
    sends its bytes; another publisher gets the message object)."""
    if type(pub) is VectorPublisher and pub.topic == topic:
        pub.publish_values(t, values)
    else:
        pub.publish(itf.pack(t, values, itf.VECTOR_TOPICS[topic].names))


def _json_parameter(node: Node, name: str, default: str):
    """A parameter holding JSON (a scenario's faults or sensors section): the parsed
    value, or ParameterError naming the parameter."""
    text = node.declare_parameter(name, default).value
    try:
        return json.loads(text)
    except (TypeError, ValueError) as err:
        raise ParameterError(f"parameter {name} must be JSON, got {text!r}: {err}") from None


def declare_run_config(node: Node) -> RunConfig:
    """Declare seed, start_sections, t_start_s, t_end_s, tick_s, control_period_s,
    handover_s, faults and sensors; return the RunConfig. start_sections (5 doubles) is
    where the start sequence ramps the valves; unset, the nominal sections. A node's
    default window is the whole start-up: t_start_s 0. faults and sensors are JSON
    (`Faults.to_mapping`, `SensorSpec.to_mapping`: what a scenario file says), the same
    string for every node of a run, so each derives the same hardware."""
    d = RunConfig()
    seed = node.declare_parameter("seed", d.seed).value
    start = node.declare_parameter("start_sections", Parameter.Type.DOUBLE_ARRAY).value
    t0 = node.declare_parameter("t_start_s", 0.0).value
    t1 = node.declare_parameter("t_end_s", d.t_end_s).value
    tick = node.declare_parameter("tick_s", d.tick_s).value
    per = node.declare_parameter("control_period_s", d.control_period_s).value
    hand = node.declare_parameter("handover_s", d.handover_s).value
    faults = Faults.from_mapping(_json_parameter(node, "faults", "[]"))
    sensors = SensorSpec.from_mapping(_json_parameter(node, "sensors", "{}"))
    return RunConfig(seed=int(seed), t_start_s=float(t0), t_end_s=float(t1), tick_s=float(tick),
                     control_period_s=float(per), handover_s=float(hand), faults=faults,
                     sensors=sensors, start_sections=None if start is None else tuple(start))


def declare_run_mode(node: Node) -> RunMode:
    """Declare `mode` (lockstep | realtime, default lockstep) and return it parsed.

    Every node of the graph takes it, so the whole graph can be started with
    the same run parameters; a value other than the two is a ParameterError.
    """
    return parse_run_mode(node.declare_parameter("mode", RunMode.LOCKSTEP.value).value)


class ClockWatchdog:
    """Tells a node when the plant is gone, so it can stop cleanly.

    It does not listen to /clock (a callback per tick in every process would
    cost the lockstep graph its speed): a wall-clock timer checks the graph.
    `stalled()` is true once somebody has published /clock and nobody has
    for timeout_s. A node killed outright stays in the graph until DDS notices
    (its lease); the launcher stops the graph at once in that case.
    """

    def __init__(self, node: Node, timeout_s: float, period_s: float = 0.1) -> None:
        self.node = node
        self.timeout_s = timeout_s
        self.seen = False
        self.gone_since: float | None = None
        node.create_timer(period_s, self._on_check, clock=rclpy.clock.Clock())

    def _on_check(self) -> None:
        if self.node.count_publishers(itf.TOPIC_CLOCK) > 0:
            self.seen, self.gone_since = True, None
        elif self.seen and self.gone_since is None:
            self.gone_since = time.monotonic()

    def stalled(self) -> bool:
        return self.gone_since is not None and time.monotonic() - self.gone_since > self.timeout_s


def spin_until(node: Node, stopped: Callable[[], bool],
               pumped_topics: Collection[str] | None = None, timeout_s: float = 0.1,
               after: Callable[[], None] | None = None) -> None:
    """Serve `node` until rclpy shuts down or `stopped()` is true.

    pumped_topics: its subscriptions on these topics (the per-tick ones) are
    served by an `InputPump`, the rest by the executor; None: all by the
    executor. after: called after each take of pumped messages.
    """
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if pumped_topics is None:
        while rclpy.ok() and not stopped():
            executor.spin_once(timeout_sec=timeout_s)
        return
    pump = InputPump(node, executor, pumped_topics)
    while rclpy.ok() and not stopped():
        if pump.spin_once(timeout_s) and after is not None:
            after()


def _params_files(args: Sequence[str]) -> list[str]:
    """The --params-file paths among rclpy's arguments."""
    files, in_ros = [], False
    for i, arg in enumerate(args):
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif in_ros and arg == "--params-file" and i + 1 < len(args):
            files.append(args[i + 1])
    return files


def _section_matches(section: object, node: Node) -> bool:
    if not isinstance(section, str):
        return False
    name = node.get_fully_qualified_name()
    return section in {"/**", "/*", node.get_name(), name} or (
        "*" in section and fnmatch.fnmatchcase(name, "/" + section.lstrip("/")))


def check_parameters(node: Node, args: Sequence[str] | None = None,
                     allowed: Callable[[str], bool] | None = None) -> None:
    """ParameterError for a parameter given to `node` that it does not declare (a typo,
    e.g. mpc.bogus:=1, would otherwise be ignored) and for a --params-file none of whose
    sections names this node (a misspelt node name: the whole file would be ignored).
    `allowed(name)`: undeclared names the node takes on purpose (the controller: the
    tuning of the other controllers in the same file)."""
    parameters = getattr(node, "_parameters", None)  # rclpy keeps no public list
    if parameters is None:  # not an rclpy Node (a test's stand-in)
        return
    declared = set(parameters)
    given = set(getattr(node, "_parameter_overrides", {}))
    unknown = sorted(n for n in given - declared if allowed is None or not allowed(n))
    if unknown:
        raise ParameterError(f"unknown parameter(s) for {node.get_name()}: "
                             f"{', '.join(unknown)}")
    for path in _params_files(sys.argv if args is None else args):
        try:
            with open(path, encoding="utf-8") as f:
                doc = yaml.safe_load(f)
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
            raise ParameterError(f"cannot read --params-file {path}: {err}") from err
        sections = list(doc) if isinstance(doc, dict) else []
        if not any(_section_matches(s, node) for s in sections):
            raise ParameterError(f"--params-file {path} has no section for node "
                                 f"{node.get_name()} (sections: "
                                 f"{', '.join(map(str, sections)) or 'none'})")


def _one_line(err: BaseException) -> str:
    text = " ".join(line.strip() for line in str(err).splitlines() if line.strip())
    return text or type(err).__name__


NodeT = TypeVar("NodeT", bound=Node)


def run_node(name: str, make: Callable[[], NodeT], serve: Callable[[NodeT], int | None],
             args: Sequence[str] | None = None, *,
             on_stop: Callable[[NodeT], int | None] | None = None,
             failures: tuple[type[Exception], ...] = (),
             interrupted: int = EXIT_INTERRUPTED,
             signal_handlers: bool = True) -> int:
    """The `main` of a node process: init rclpy, build with `make`, `serve`, clean up.

    Returns the exit code, for ``sys.exit``:

    * `serve(node)`'s own code (None: `EXIT_OK`);
    * `EXIT_BAD_PARAMETER` when `make` raises one of `BAD_PARAMETER_ERRORS` (a
      parameter the node refuses, or rclpy's refusal of a value's type),
      printed as one line ``NAME: bad parameter: REASON`` on stderr;
    * `EXIT_FAILED` when `make` or `serve` raises one of `failures`, printed as
      ``NAME: error: REASON``;
    * `interrupted` on Ctrl-C / SIGINT (KeyboardInterrupt, or rclpy's context
      shut down from outside): `EXIT_INTERRUPTED`, or `EXIT_OK` for a node
      whose normal end is being stopped by its launcher.

    `name` is the node's name (for the messages). `on_stop(node)` runs before
    the node is destroyed (printed reports: after a SIGINT the ROS context may
    already be shut down, so logging is not safe there); a code it returns is
    used when the run itself had none but `EXIT_OK`. The node is always
    destroyed and rclpy shut down. `signal_handlers` False: rclpy installs none
    (the node handles SIGINT and SIGTERM itself).
    """
    _timeline(name, "imported")
    options = SignalHandlerOptions.ALL if signal_handlers else SignalHandlerOptions.NO
    rclpy.init(args=None if args is None else list(args), signal_handler_options=options)
    node = None
    code = EXIT_OK
    try:
        try:
            with _profiled(name, "make"):
                node = make()
            check_parameters(node, args, getattr(node, "allowed_undeclared", None))
            _timeline(name, "built")
        except BAD_PARAMETER_ERRORS as err:
            print(f"{name}: bad parameter: {_one_line(err)}", file=sys.stderr, flush=True)
            if node is not None:  # built, then refused by check_parameters: no report
                node.destroy_node()
                node = None
            return EXIT_BAD_PARAMETER
        with _profiled(name, "serve"):
            code = serve(node) or EXIT_OK
    except failures as err:
        print(f"{name}: error: {_one_line(err)}", file=sys.stderr, flush=True)
        code = EXIT_FAILED
    except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C / SIGINT
        _ignore_stop_signals()
        code = interrupted
    except Exception as err:
        _ignore_stop_signals()
        if _context_ok() and not _interrupted_call(err):
            raise
        # a stop signal shut rclpy's context down in the middle of a call (a take or a
        # publish fails on the invalid context): the node was stopped, not broken
        code = interrupted
    finally:
        if node is not None:
            stop_code = on_stop(node) if on_stop is not None else None
            if code == EXIT_OK and stop_code:
                code = stop_code
            # the node's final line: what its inputs dropped, by topic and cause
            print(f"[{name}] {drop_line(node)}", flush=True)
            node.destroy_node()
        if _context_ok():
            rclpy.shutdown()
    return code


#: Environment variable naming a folder: each node then profiles its build and its
#: service (cProfile) into NAME.make.prof and NAME.serve.prof there, with the time its
#: garbage collections took (NAME.PART.gc.json) (a diagnosis aid).
PROFILE_DIR_ENV = "LPRE_PROFILE_DIR"
#: Environment variable naming a folder: each node then appends when its process
#: started, its imports were done and it was built to NAME.timeline.jsonl there.
TIMELINE_DIR_ENV = "LPRE_TIMELINE_DIR"


@contextlib.contextmanager
def _profiled(name: str, part: str) -> Iterator[None]:
    """cProfile the block into $LPRE_PROFILE_DIR/NAME.PART.prof when the variable is set."""
    folder = os.environ.get(PROFILE_DIR_ENV)
    if not folder:
        yield
        return
    import cProfile

    gc_s = [0.0, 0.0, 0.0]
    gc_n = [0, 0, 0]
    started = [0.0]

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            started[0] = time.perf_counter()
        else:
            gc_s[info["generation"]] += time.perf_counter() - started[0]
            gc_n[info["generation"]] += 1

    gc.callbacks.append(on_gc)
    profile = cProfile.Profile()
    profile.enable()
    try:
        yield
    finally:
        profile.disable()
        gc.callbacks.remove(on_gc)
        os.makedirs(folder, exist_ok=True)
        profile.dump_stats(os.path.join(folder, f"{name}.{part}.prof"))
        with open(os.path.join(folder, f"{name}.{part}.gc.json"), "w", encoding="utf-8") as f:
            json.dump({"seconds": gc_s, "collections": gc_n}, f)


def _timeline(name: str, event: str) -> None:
    """With LPRE_TIMELINE_DIR set: append ``{"event", "epoch_s", "process_start_s"}`` to
    NAME.timeline.jsonl there (where a node's start-up time goes: imports, build)."""
    folder = os.environ.get(TIMELINE_DIR_ENV)
    if not folder:
        return
    fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
    boot = next(float(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                if line.startswith("btime"))
    start = boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, f"{name}.timeline.jsonl"), "a", encoding="utf-8") as f:
        f.write(json.dumps({"event": event, "epoch_s": time.time(),
                            "process_start_s": start}) + "\n")


def _ignore_stop_signals() -> None:
    """Once a node is being stopped, a second SIGINT or SIGTERM (the launcher escalates)
    must not interrupt its clean-up with a traceback: the stop is already under way."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def _interrupted_call(err: Exception) -> bool:
    """A stop signal that landed inside an rclpy call: pybind11 turns the pending
    KeyboardInterrupt into this RuntimeError while it converts the call's result."""
    return isinstance(err, RuntimeError) and "Unable to convert call argument" in str(err)


def _context_ok() -> bool:
    """rclpy.ok(), False where a stop signal interrupts the check itself."""
    try:
        return rclpy.ok()
    except KeyboardInterrupt:
        return False
