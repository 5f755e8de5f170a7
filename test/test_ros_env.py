"""The ros_env fixture: a spawned node sees localhost-only discovery and the fixture's domain,
and two nodes in that domain talk to each other (while a third, in another domain, hears nothing)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

TOPIC = "cvo_test/ros_env_chatter"

LISTENER = textwrap.dedent(f"""
    import os, sys, time
    import rclpy
    from std_msgs.msg import String
    window = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("ros_env_listener")
    print("ENV", os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"), os.environ.get("ROS_DOMAIN_ID"),
          node.context.get_domain_id(), flush=True)
    got = []
    node.create_subscription(String, "{TOPIC}", lambda m: got.append(m.data), 10)
    end = time.monotonic() + window
    while not got and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("GOT", got[0] if got else "-", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
""")

TALKER = textwrap.dedent(f"""
    import sys, time
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("ros_env_talker")
    pub = node.create_publisher(String, "{TOPIC}", 10)
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end:  # bounded: the test stops it sooner
        pub.publish(String(data="hello from domain " + str(node.context.get_domain_id())))
        time.sleep(0.05)
    node.destroy_node()
    rclpy.try_shutdown()
""")


def _spawn(code, env, *args):
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _finish(proc, timeout):
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def test_spawned_nodes_see_the_fixture_and_talk(ros_env):
    domain = int(ros_env["ROS_DOMAIN_ID"])
    assert ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    other_env = dict(ros_env, ROS_DOMAIN_ID=str(domain + 50 if domain < 150 else domain - 50))
    talker = _spawn(TALKER, ros_env, 40)
    try:
        listener = _spawn(LISTENER, ros_env, 25)
        stranger = _spawn(LISTENER, other_env, 4)  # another domain: must hear nothing
        rc, out = _finish(listener, 40)
        rc_other, out_other = _finish(stranger, 40)
    finally:
        talker.kill()
        talker.communicate()
    assert rc == 0, out
    assert f"ENV LOCALHOST {domain} {domain}" in out, out
    assert f"GOT hello from domain {domain}" in out, out
    assert rc_other == 0, out_other
    assert "GOT -" in out_other, out_other
