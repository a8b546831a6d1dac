#!/usr/bin/env python3
"""The shortest complete pegtwin twin client in Python: paho-mqtt and msgpack only, no pegtwin import.

It asks for a game (or follows one), prints every move, and at each grab prints the hand's world position,
computed from the retained scene and the pose with the forward kinematics of docs/contract.md.

    python3 examples/python_client.py --broker mqtt://127.0.0.1:1883 --score 26
"""

from __future__ import annotations

import argparse
import struct
import sys
import threading
import time
import uuid
from urllib.parse import urlparse

import msgpack
import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion


def qmul(a: list[float], b: list[float]) -> list[float]:  # Hamilton product, x y z w
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]


def rotate(q: list[float], v: list[float]) -> list[float]:
    x, y, z, _ = qmul(qmul(q, [*v, 0.0]), [-q[0], -q[1], -q[2], q[3]])
    return [x, y, z]


def joint_positions(scene: dict, pose: dict) -> list[list[float]]:
    joints = scene["skeleton"]["joints"]
    local = [list(struct.unpack_from("<4f", pose["rotations"], 16 * i)) for i in range(len(joints))]
    rot, pos = [qmul(list(pose["root_rot"]), local[0])], [list(pose["root_pos"])]
    for i in range(1, len(joints)):
        p = joints[i]["parent"]
        rot.append(qmul(rot[p], local[i]))
        pos.append([a + b for a, b in zip(pos[p], rotate(rot[p], joints[i]["offset"]), strict=True)])
    return pos


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--broker", default="mqtt://127.0.0.1:1883")
    ap.add_argument("--score", type=int, default=26, help="ask for a game that leaves this many pegs")
    ap.add_argument("--game", help="follow this game instead of asking for one")
    ap.add_argument("--realtime", action="store_true", help="ask for poses at wall-clock pace")
    ap.add_argument("--timeout", type=float, default=600.0)
    args = ap.parse_args()
    url = urlparse(args.broker)
    game_id = args.game or f"py-{uuid.uuid4().hex[:8]}"
    root = "pegtwin/v1"
    state: dict = {"scene": None, "done": False}

    def on_message(client: mqtt.Client, userdata: object, msg: mqtt.MQTTMessage) -> None:
        if not msg.payload:
            return
        m = msgpack.unpackb(msg.payload, raw=False)
        if m["type"] == "pegtwin.scene":
            state["scene"] = m
        elif m["type"] == "pegtwin.move":
            print(f"move {m['seq']}: {m['from_cell']} -> {m['to_cell']} over {m['over_cell']}, "
                  f"{m['pegs_left']} pegs left", flush=True)
        elif m["type"] == "pegtwin.pose" and state["scene"] is not None:
            for event in m["events"]:
                if event["kind"] == "grab":
                    skeleton = state["scene"]["skeleton"]
                    hand = [j["name"] for j in skeleton["joints"]].index(skeleton["hands"][0])
                    x, y, z = joint_positions(state["scene"], m)[hand]
                    print(f"grab peg {event['peg']} at cell {event['cell']}: hand at {x:.4f} {y:.4f} {z:.4f}",
                          flush=True)
            state["done"] = state["done"] or m["last"]
        elif m["type"] == "pegtwin.game_status" and m["phase"] == "failed":
            print(f"game failed: {m.get('error')}", file=sys.stderr, flush=True)
            state["done"] = True

    subscribed = threading.Event()
    client = mqtt.Client(CallbackAPIVersion.VERSION2, protocol=mqtt.MQTTv5)
    client.on_message = on_message
    client.on_subscribe = lambda *a: subscribed.set()
    client.connect(url.hostname or "127.0.0.1", url.port or 1883)
    client.subscribe([(f"{root}/scene", 1), (f"{root}/games/{game_id}/moves", 1), (f"{root}/games/{game_id}/pose", 0),
                      (f"{root}/games/{game_id}/status", 1)])
    client.loop_start()
    if not subscribed.wait(10):  # subscribed before the request, so no move is missed
        print("the broker did not acknowledge the subscription", file=sys.stderr)
        return 1
    if not args.game:
        request = {"type": "pegtwin.game_request", "version": 1, "ts": time.time(), "game_id": game_id,
                   "score": args.score, "realtime": args.realtime, "fps": 30}
        client.publish(f"{root}/requests/game", msgpack.packb(request), qos=1)
    deadline = time.monotonic() + args.timeout
    while not state["done"] and time.monotonic() < deadline:
        time.sleep(0.05)
    client.loop_stop()
    client.disconnect()
    return 0 if state["done"] else 1


if __name__ == "__main__":
    sys.exit(main())
