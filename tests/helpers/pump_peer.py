"""Test peer of lpre_plant.graph.input_pump: one process, a talker node and a pumped
listener node; prints one JSON line with what the listener saw.

python tests/helpers/pump_peer.py N
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from lpre_plant.graph import contract as itf
from lpre_plant.graph.input_pump import InputPump, LatestClock


def main() -> None:
    n = int(sys.argv[1])
    rclpy.init()
    talker = rclpy.create_node("pump_peer_talker")
    listener = rclpy.create_node("pump_peer_listener")
    qos = itf.qos_for(itf.TOPIC_STATE).to_rclpy()
    pub = talker.create_publisher(Float64MultiArray, itf.TOPIC_STATE, qos)
    clock_pub = talker.create_publisher(Clock, itf.TOPIC_CLOCK,
                                        itf.qos_for(itf.TOPIC_CLOCK).to_rclpy())
    clock = LatestClock(listener)
    got: list[float] = []
    timer_calls = [0]
    executor = SingleThreadedExecutor()
    executor.add_node(listener)
    pump = InputPump(listener, executor, {itf.TOPIC_STATE}, service_period_s=0.01)
    # created after the pump: it must be picked up at the next spin
    listener.create_subscription(Float64MultiArray, itf.TOPIC_STATE,
                                 lambda m: got.append(m.data[0]), qos)
    listener.create_timer(0.01, lambda: timer_calls.__setitem__(0, timer_calls[0] + 1))
    before_clock = clock.now_s()
    while pub.get_subscription_count() < 1 or clock_pub.get_subscription_count() < 1:
        pump.spin_once(0.01)
    pump.spin_once(0.2)  # discovery settles both ways
    for sec in (1, 2, 3):
        clock_pub.publish(Clock(clock=itf_time(sec)))
    for k in range(n):
        msg = Float64MultiArray()
        msg.data = [float(k)]
        pub.publish(msg)
    deadline = time.monotonic() + 10.0
    handled = 0
    wall0 = time.monotonic()
    while len(got) < n and time.monotonic() < deadline:
        handled += pump.spin_once(0.05)
    while time.monotonic() - wall0 < 0.3:
        handled += pump.spin_once(0.05)
    # timers keep being served while pumping: counted over 0.3 s with nothing queued
    # (while messages wait, each executor service may go to one of them instead)
    calls0, idle0 = timer_calls[0], time.monotonic()
    while time.monotonic() - idle0 < 0.3:
        handled += pump.spin_once(0.05)
    idle_calls = timer_calls[0] - calls0
    # a burst of 10 with `until` after the third: the call stops there, the rest follow
    base = len(got)
    for k in range(n, n + 10):
        msg = Float64MultiArray()
        msg.data = [float(k)]
        pub.publish(msg)
    time.sleep(0.2)  # all 10 queued
    until_first = pump.spin_once(0.05, until=lambda: len(got) >= base + 3)
    until_got = len(got) - base
    while len(got) < n + 10 and time.monotonic() < deadline + 5.0:
        pump.spin_once(0.05)
    time.sleep(0.1)
    print(json.dumps({"got": got[:n], "handled": handled, "timer_calls": idle_calls,
                      "before_clock": before_clock, "clock": clock.now_s(),
                      "until_first": until_first, "until_got": until_got,
                      "burst": got[n:]}), flush=True)
    clock.destroy()
    listener.destroy_node()
    talker.destroy_node()
    rclpy.shutdown()


def itf_time(sec: int):
    from builtin_interfaces.msg import Time

    return Time(sec=sec, nanosec=500_000_000)


if __name__ == "__main__":
    main()
