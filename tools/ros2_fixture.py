#!/usr/bin/env python3
"""A bodyfuse recording as ROS 2 data, written by independent ROS 2 tooling (dev-only).

The CDR payloads are made by `mcap_ros2`'s serializer from the sensor_msgs message
definitions below (not by bodyfuse's code), so bodyfuse's decoder is checked against another
implementation:

  ros2_fixture.py mcap <recording> <out.mcap> [--color-encoding rgb8|bgr8] [--depth-encoding 16UC1|32FC1]
      a ROS 2 bag (MCAP, zstd chunks, profile ros2) with, per camera, /<id>/color/image_raw,
      /<id>/depth/image_raw and /<id>/color/camera_info, stamped t0 + frame / fps (+ a
      per-camera jitter under a millisecond), and <out.mcap>.topics.yaml, the topic mapping
  ros2_fixture.py publish <recording> --connect tcp/127.0.0.1:7448 [--layout rmw_zenoh|bridge]
      the same messages published live over Zenoh (eclipse-zenoh) in the rmw_zenoh key layout
      (<domain>/<topic>/<type>/<hash>) or zenoh-bridge-ros2dds's (<topic>), at --fps

Needs (dev-only, `bash tools/setup.sh --dev` puts them in .pydev/): mcap, mcap-ros2-support,
eclipse-zenoh, pillow, pyyaml.
"""
import argparse
import array
import os
import sys
import time

import yaml
from PIL import Image

from mcap_ros2._dynamic import serialize_dynamic

TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
SEP = "=" * 80 + "\n"
IMAGE_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n" + SEP + "MSG: std_msgs/Header\n" + HEADER + SEP + "MSG: builtin_interfaces/Time\n" + TIME
)
INFO_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
    "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
    "sensor_msgs/RegionOfInterest roi\n"
    + SEP + "MSG: std_msgs/Header\n" + HEADER
    + SEP + "MSG: builtin_interfaces/Time\n" + TIME
    + SEP + "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
)
T0_S = 1_700_000_000


def load(rec):
    with open(os.path.join(rec, "rig.yaml")) as f:
        rig = yaml.safe_load(f)
    info = {}
    p = os.path.join(rec, "recording.yaml")
    if os.path.exists(p):
        with open(p) as f:
            info = yaml.safe_load(f) or {}
    frames = info.get("frames")
    if frames is None:
        cam0 = rig["cameras"][0]["id"]
        frames = len([n for n in os.listdir(os.path.join(rec, cam0, "color")) if n[0].isdigit()])
    return rig, float(info.get("fps", 30.0)), int(frames)


def stamp(frame, fps, cam_k, depth):
    """Header stamp of a frame: t0 + frame / fps, jittered per camera and stream (< 1 ms)."""
    ns = int(round((frame / fps) * 1e9)) + cam_k * 200_000 + (100_000 if depth else 0)
    return {"sec": T0_S + ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def color_msg(rec, cam, frame, st, encoding):
    d = os.path.join(rec, cam["id"], "color")
    path = next(os.path.join(d, f"{frame:06d}.{e}") for e in ("png", "jpg", "jpeg") if os.path.exists(os.path.join(d, f"{frame:06d}.{e}")))
    img = Image.open(path).convert("RGB")
    w, h = img.size
    data = img.tobytes()
    if encoding == "bgr8":
        b = bytearray(data)
        b[0::3], b[2::3] = data[2::3], data[0::3]
        data = bytes(b)
    # A row padding of 4 bytes checks that the reader honours `step`.
    step = 3 * w + 4
    padded = b"".join(data[r * 3 * w:(r + 1) * 3 * w] + b"\0\0\0\0" for r in range(h))
    return {"header": {"stamp": st, "frame_id": cam["id"] + "_color"}, "height": h, "width": w,
            "encoding": encoding, "is_bigendian": 0, "step": step, "data": padded}


def depth_msg(rec, cam, frame, st, encoding, units_per_m):
    img = Image.open(os.path.join(rec, cam["id"], "depth", f"{frame:06d}.png"))
    w, h = img.size
    raw = array.array("H", img.tobytes("raw", "I;16"))
    if encoding == "16UC1":
        if abs(units_per_m - 1000.0) > 1e-9:
            raw = array.array("H", (min(65535, int(round(v / units_per_m * 1000.0))) for v in raw))
        data, step = raw.tobytes(), 2 * w
    else:
        data = array.array("f", ((v / units_per_m) if v else float("nan") for v in raw)).tobytes()
        step = 4 * w
    return {"header": {"stamp": st, "frame_id": cam["id"] + "_depth"}, "height": h, "width": w,
            "encoding": encoding, "is_bigendian": 0, "step": step, "data": data}


def info_msg(cam, st):
    c = cam["color"]
    fx, fy, cx, cy = c["fx"], c["fy"], c["cx"], c["cy"]
    d = list((c.get("distortion") or {}).get("coeffs", [0.0] * 5))
    return {"header": {"stamp": st, "frame_id": cam["id"] + "_color"}, "height": c["height"], "width": c["width"],
            "distortion_model": "plumb_bob", "d": [float(x) for x in d],
            "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0], "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "p": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def topics(cam_id):
    return {"color": f"/{cam_id}/color/image_raw", "depth": f"/{cam_id}/depth/image_raw", "camera_info": f"/{cam_id}/color/camera_info"}


def messages(rec, frame, rig, fps, args):
    """(topic, type, msg) of every camera's colour, depth and camera info of one frame."""
    for k, cam in enumerate(rig["cameras"]):
        t = topics(cam["id"])
        units = float(cam.get("depth_units_per_m", 1000.0))
        yield t["color"], "sensor_msgs/msg/Image", color_msg(rec, cam, frame, stamp(frame, fps, k, False), args.color_encoding)
        yield t["depth"], "sensor_msgs/msg/Image", depth_msg(rec, cam, frame, stamp(frame, fps, k, True), args.depth_encoding, units)
        yield t["camera_info"], "sensor_msgs/msg/CameraInfo", info_msg(cam, stamp(frame, fps, k, False))


def write_mapping(path, rig_path, rig, layout):
    m = {"rig": os.path.abspath(rig_path), "sync_tolerance_s": 0.002, "layout": layout, "domain_id": 0,
         "cameras": {c["id"]: topics(c["id"]) for c in rig["cameras"]}}
    with open(path, "w") as f:
        yaml.safe_dump(m, f, sort_keys=False)


def cmd_mcap(args):
    from mcap_ros2.writer import Writer
    rig, fps, n = load(args.recording)
    with open(args.out, "wb") as f:
        w = Writer(f)
        schemas = {"sensor_msgs/msg/Image": w.register_msgdef("sensor_msgs/msg/Image", IMAGE_DEF),
                   "sensor_msgs/msg/CameraInfo": w.register_msgdef("sensor_msgs/msg/CameraInfo", INFO_DEF)}
        for frame in range(n):
            for topic, typ, msg in messages(args.recording, frame, rig, fps, args):
                st = msg["header"]["stamp"]
                t_ns = st["sec"] * 1_000_000_000 + st["nanosec"]
                w.write_message(topic, schemas[typ], msg, log_time=t_ns, publish_time=t_ns)
        w.finish()
    write_mapping(args.out + ".topics.yaml", os.path.join(args.recording, "rig.yaml"), rig, "rmw_zenoh")
    print(f"wrote {args.out} ({n} frames, {len(rig['cameras'])} cameras) and {args.out}.topics.yaml")


def cmd_publish(args):
    import zenoh
    rig, fps, n = load(args.recording)
    enc = {"sensor_msgs/msg/Image": serialize_dynamic("sensor_msgs/msg/Image", IMAGE_DEF)["sensor_msgs/msg/Image"],
           "sensor_msgs/msg/CameraInfo": serialize_dynamic("sensor_msgs/msg/CameraInfo", INFO_DEF)["sensor_msgs/msg/CameraInfo"]}
    mangled = {"sensor_msgs/msg/Image": "sensor_msgs::msg::dds_::Image_", "sensor_msgs/msg/CameraInfo": "sensor_msgs::msg::dds_::CameraInfo_"}
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("connect/endpoints", "[" + ",".join(f'"{c}"' for c in args.connect) + "]")
    session = zenoh.open(conf)
    pubs = {}

    def key(topic, typ):
        t = topic.lstrip("/")
        return f"{args.domain}/{t}/{mangled[typ]}/RIHS01_0000" if args.layout == "rmw_zenoh" else t

    # Declare every publisher first and wait until each has a subscriber (the camera nodes),
    # so that no frame is sent before they listen.
    for topic, typ, _ in messages(args.recording, 0, rig, fps, args):
        # Block rather than drop when the link is busy (Zenoh's default drops under congestion).
        pubs[key(topic, typ)] = session.declare_publisher(key(topic, typ), congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.time() + args.wait_subscribers_s
    while time.time() < deadline and not all(p.matching_status.matching for p in pubs.values()):
        time.sleep(0.05)
    unmatched = [k for k, p in pubs.items() if not p.matching_status.matching]
    if unmatched:
        print(f"no subscriber for {', '.join(unmatched)} after {args.wait_subscribers_s} s", file=sys.stderr)
    frames = list(range(n)) * args.repeat
    t_start = time.time()
    for k, frame in enumerate(frames):
        due = t_start + k / args.fps
        time.sleep(max(0.0, due - time.time()))
        for topic, typ, msg in messages(args.recording, frame, rig, fps, args):
            if args.repeat > 1:
                # Later replays continue the stamps, so that each is a new frame.
                off = (k // n) * (n / fps) * 1e9
                ns = msg["header"]["stamp"]["sec"] * 1_000_000_000 + msg["header"]["stamp"]["nanosec"] + int(off)
                msg["header"]["stamp"] = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
            kx = key(topic, typ)
            if kx not in pubs:
                pubs[kx] = session.declare_publisher(kx)
            pubs[kx].put(bytes(enc[typ](msg)))
    print(f"published {len(frames)} frames of {len(rig['cameras'])} cameras ({args.layout} layout)")
    time.sleep(0.5)
    session.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("mcap", "publish"):
        p = sub.add_parser(name)
        p.add_argument("recording")
        p.add_argument("--color-encoding", choices=["rgb8", "bgr8"], default="rgb8")
        p.add_argument("--depth-encoding", choices=["16UC1", "32FC1"], default="16UC1")
        if name == "mcap":
            p.add_argument("out")
        else:
            p.add_argument("--connect", action="append", required=True)
            p.add_argument("--layout", choices=["rmw_zenoh", "bridge"], default="rmw_zenoh")
            p.add_argument("--domain", type=int, default=0)
            p.add_argument("--fps", type=float, default=5.0)
            p.add_argument("--repeat", type=int, default=1)
            p.add_argument("--wait-subscribers-s", type=float, default=20.0)
            p.add_argument("--mapping", help="also write the topic mapping here")
    args = ap.parse_args()
    if args.cmd == "publish" and args.mapping:
        rig, _, _ = load(args.recording)
        write_mapping(args.mapping, os.path.join(args.recording, "rig.yaml"), rig, args.layout)
    {"mcap": cmd_mcap, "publish": cmd_publish}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
