"""rosbag2 writing and reading: CDR codec, both storages, every encoding, errors naming bag/topic/index."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.recordings.info import bag_info
from skillformer_core.bag import (
    COMPRESSED_IMAGE_TYPE,
    IMAGE_TYPE,
    BagReader,
    BagWriter,
    encode_compressed_cdr,
    encode_image_cdr,
    find_bags,
    load_msg_definitions,
    make_typestore,
    parse_compressed_cdr,
    parse_image_cdr,
    project_msg_dir,
)
from skillformer_core.errors import BagError
from skillformer_core.images import image_to_raw, resize

T0 = 1_700_000_000_123_456_789
STORAGES = ["mcap", "sqlite3"]


def frame(k: int, h: int = 24, w: int = 32) -> np.ndarray:
    """A moving gradient: every frame distinct, smooth enough for JPEG."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack(
        [(x * 255 // w + 7 * k) % 256, (y * 255 // h + 3 * k) % 256, np.full_like(x, (11 * k) % 256)], axis=-1
    ).astype(np.uint8)


@pytest.fixture(scope="module")
def store():
    return make_typestore()


def ros_image(store, stamp_ns: int, frame_id: str, rgb: np.ndarray, encoding: str):
    t = store.types
    data, step = image_to_raw(rgb, encoding)
    return t[IMAGE_TYPE](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame_id
        ),
        height=rgb.shape[0], width=rgb.shape[1], encoding=encoding, is_bigendian=0, step=step,
        data=np.frombuffer(data, dtype=np.uint8),
    )


# -- CDR codec -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("frame_id", ["", "c", "cam", "camera_color_optical_frame"])
@pytest.mark.parametrize("encoding", ["rgb8", "bgra8", "mono8"])
def test_image_cdr_matches_rosbags_serializer(store, frame_id: str, encoding: str) -> None:
    rgb = frame(3, 5, 7)
    msg = ros_image(store, T0, frame_id, rgb, encoding)
    expected = bytes(store.serialize_cdr(msg, IMAGE_TYPE))
    data, step = image_to_raw(rgb, encoding)
    assert encode_image_cdr(T0, frame_id, 5, 7, encoding, step, data) == expected
    parsed = parse_image_cdr(expected)
    assert (parsed.stamp_ns, parsed.frame_id, parsed.height, parsed.width, parsed.encoding, parsed.step) == (
        T0, frame_id, 5, 7, encoding, step)
    assert bytes(parsed.data) == data


@pytest.mark.parametrize("fmt", ["jpeg", "rgb8; png compressed bgr8"])
def test_compressed_cdr_matches_rosbags_serializer(store, fmt: str) -> None:
    t = store.types
    msg = t[COMPRESSED_IMAGE_TYPE](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id="ab"),
        format=fmt, data=np.arange(13, dtype=np.uint8),
    )
    expected = bytes(store.serialize_cdr(msg, COMPRESSED_IMAGE_TYPE))
    assert encode_compressed_cdr(5_000_000_007, "ab", fmt, bytes(range(13))) == expected
    parsed = parse_compressed_cdr(expected)
    assert (parsed.stamp_ns, parsed.frame_id, parsed.format, bytes(parsed.data)) == (5_000_000_007, "ab", fmt,
                                                                                     bytes(range(13)))


def test_big_endian_cdr_is_parsed(store) -> None:
    msg = ros_image(store, T0, "cam", frame(1, 3, 4), "rgb8")
    big = bytes(store.serialize_cdr(msg, IMAGE_TYPE, little_endian=False))
    assert big[:2] == b"\x00\x00"
    parsed = parse_image_cdr(big)
    assert parsed.stamp_ns == T0 and parsed.width == 4 and parsed.height == 3 and parsed.encoding == "rgb8"
    np.testing.assert_array_equal(parsed.to_rgb(), frame(1, 3, 4))


def test_every_truncation_of_a_message_is_rejected(store) -> None:
    full = bytes(store.serialize_cdr(ros_image(store, T0, "cam", frame(1, 3, 4), "rgb8"), IMAGE_TYPE))
    for cut in range(len(full)):
        with pytest.raises(ValueError, match="sensor_msgs/msg/Image"):
            parse_image_cdr(full[:cut])
    with pytest.raises(ValueError, match="unexpected bytes"):
        parse_image_cdr(full + b"\x00" * 8)


def test_corrupt_fields_are_rejected() -> None:
    good = bytearray(encode_image_cdr(T0, "cam", 2, 2, "rgb8", 6, bytes(12)))
    bad = bytearray(good)
    bad[:2] = b"\x00\x07"  # XCDR2: not what rosbag2 records
    with pytest.raises(ValueError, match="encapsulation"):
        parse_image_cdr(bytes(bad))
    bad = bytearray(good)
    bad[19] = ord("x")  # frame_id NUL: 4 header + 8 stamp + 4 length, then "cam\0" at 16..19
    with pytest.raises(ValueError, match="NUL"):
        parse_image_cdr(bytes(bad))
    bad = bytearray(good)
    bad[8:12] = (2_000_000_000).to_bytes(4, "little")  # nanosec >= 1e9
    with pytest.raises(ValueError, match="nanosec"):
        parse_image_cdr(bytes(bad))
    with pytest.raises(BagError, match="data length"):
        encode_image_cdr(T0, "", 2, 2, "rgb8", 6, bytes(11))


# -- write + read ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("storage", STORAGES)
def test_every_encoding_round_trips(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    encodings = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"]
    with BagWriter(bag, storage=storage) as w:
        for e in encodings:
            w.add_image_topic(f"/raw/{e}", qos="sensor_data")
        w.add_image_topic("/jpeg", compressed=True)
        w.add_image_topic("/png", compressed=True)
        for k in range(4):
            stamp = T0 + k * 33_000_000
            for e in encodings:
                w.write_image(f"/raw/{e}", stamp, frame(k), encoding=e, frame_id="cam", log_time_ns=stamp + 5_000_000)
            w.write_compressed("/jpeg", stamp, frame(k), "jpeg", quality=95, log_time_ns=stamp + 6_000_000)
            w.write_compressed("/png", stamp, frame(k), "png", log_time_ns=stamp + 7_000_000)
    topics = [f"/raw/{e}" for e in encodings] + ["/jpeg", "/png"]
    with BagReader(bag) as r:
        assert r.storage == storage
        assert r.counts == dict.fromkeys(topics, 4)
        assert r.qos("/raw/rgb8")[0].depth == 5
        records = list(r.images(topics))
    assert len(records) == 4 * len(topics)
    assert [rec.log_time_ns for rec in records] == sorted(rec.log_time_ns for rec in records)
    for rec in records:
        k = rec.index
        assert rec.stamp_ns == T0 + k * 33_000_000
        assert rec.log_time_ns > rec.stamp_ns
        rgb = rec.decode()
        assert rgb.shape == (24, 32, 3) and rgb.dtype == np.uint8
        if rec.topic == "/raw/mono8":
            gray = image_to_raw(frame(k), "mono8")[0]
            np.testing.assert_array_equal(rgb[..., 1], np.frombuffer(gray, np.uint8).reshape(24, 32))
        elif rec.topic == "/jpeg":
            assert np.abs(rgb.astype(int) - frame(k)).mean() < 6
        else:
            np.testing.assert_array_equal(rgb, frame(k))
        assert rec.message().frame_id == ("cam" if rec.topic.startswith("/raw") else "")
        np.testing.assert_array_equal(rec.decode(size=(16, 12))[..., 0], resize(rgb, (16, 12))[..., 0]) if \
            rec.topic.startswith("/raw") else None


@pytest.mark.parametrize("storage", STORAGES)
def test_reader_yields_log_time_order_across_topics(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    with BagWriter(bag, storage=storage) as w:
        # Written out of log-time order: the reader must sort (rosbag2 play order is log time).
        for k in (3, 0, 2, 1):
            w.write_image("/a", T0 + k, frame(k), log_time_ns=T0 + 10 * k)
            w.write_image("/b", T0 + k, frame(k), log_time_ns=T0 + 10 * k + 5)
    with BagReader(bag) as r:
        logs = [rec.log_time_ns for rec in r.images(["/a", "/b"])]
    assert logs == sorted(logs)


def test_log_time_defaults_to_stamp(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as w:
        w.write_image("/a", T0, frame(0))
    with BagReader(tmp_path / "bag") as r:
        (rec,) = r.images(["/a"])
    assert rec.log_time_ns == rec.stamp_ns == T0


def test_written_mcap_decodes_with_mcap_ros2_without_registration(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "bag"
    with BagWriter(bag, msg_definitions=load_msg_definitions(project_msg_dir(), "skillformer_msgs")) as w:
        w.write_image("/cam", T0, frame(2), encoding="bgr8", frame_id="cam")
        w.write_compressed("/cam/compressed", T0, frame(2), "jpeg")
        t = w.typestore.types
        event = t["skillformer_msgs/msg/SkillEvent"](
            header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id="x"),
            task="lamp_replacement", skill="reach bulb", skill_index=0, outcome=1, progress=0.97, threshold=0.95,
            tick=12, window_start=t["builtin_interfaces/msg/Time"](sec=2, nanosec=0),
            window_end=t["builtin_interfaces/msg/Time"](sec=3, nanosec=4), memory_slot=0, memory_size=1,
            next_skill="grasp bulb", trigger="successor",
        )
        w.write_raw("/skill_events", "skillformer_msgs/msg/SkillEvent", event, T0 + 1)
    decoded = {}
    with open(bag / "bag.mcap", "rb") as fh:
        for schema, channel, _message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            decoded[channel.topic] = (schema.name, msg)
    name, img = decoded["/cam"]
    assert name == IMAGE_TYPE and img.encoding == "bgr8" and img.header.frame_id == "cam"
    assert img.header.stamp.sec * 10**9 + img.header.stamp.nanosec == T0
    np.testing.assert_array_equal(np.frombuffer(bytes(img.data), np.uint8).reshape(24, 32, 3)[..., ::-1], frame(2))
    assert decoded["/cam/compressed"][1].format == "rgb8; jpeg compressed bgr8"
    name, ev = decoded["/skill_events"]
    assert name == "skillformer_msgs/msg/SkillEvent" and ev.skill == "reach bulb" and ev.next_skill == "grasp bulb"
    assert abs(ev.progress - 0.97) < 1e-6 and ev.tick == 12 and ev.trigger == "successor"

    from rosbags.highlevel import AnyReader  # rosbags reads the custom type from the bag alone

    with AnyReader([bag]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/skill_events")
        _, _, raw = next(reader.messages(connections=[conn]))
        assert reader.deserialize(raw, conn.msgtype).task == "lamp_replacement"


def test_write_raw_bytes_and_unknown_type(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as w:
        with pytest.raises(BagError, match="unknown message type skillformer_msgs/msg/Nope"):
            w.write_raw("/x", "skillformer_msgs/msg/Nope", b"\x00\x01\x00\x00", T0)
        w.write_raw("/cam", IMAGE_TYPE, encode_image_cdr(T0, "", 1, 1, "rgb8", 3, b"abc"), T0)
        with pytest.raises(BagError, match="topic /cam has type sensor_msgs/msg/Image"):
            w.write_compressed("/cam", T0, frame(0))
    with BagReader(tmp_path / "bag") as r:
        (rec,) = r.images(["/cam"])
        np.testing.assert_array_equal(rec.decode(), np.array([[[97, 98, 99]]], np.uint8))


def test_register_msg_dir_and_bad_definition(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as w:
        w.register_msg_dir(project_msg_dir(), "skillformer_msgs")
        assert "skillformer_msgs/msg/SkillProgress" in w.typestore.types
        with pytest.raises(BagError, match="my_msgs/msg/Bad"):
            w.register_msg_definitions({"my_msgs/msg/Bad": "floatz64 x\n"})


# -- atomicity -----------------------------------------------------------------------------------------


def test_failure_inside_writer_leaves_nothing(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    with pytest.raises(RuntimeError):
        with BagWriter(bag) as w:
            w.write_image("/a", T0, frame(0))
            raise RuntimeError("crash while recording")
    assert not bag.exists()
    assert list(tmp_path.iterdir()) == []


def test_exists_and_overwrite(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        w.write_image("/a", T0, frame(0))
    with pytest.raises(BagError, match="exists already"):
        BagWriter(bag).open()
    with BagWriter(bag, storage="sqlite3", overwrite=True) as w:
        w.write_image("/b", T0, frame(0))
        w.add_json("annotations.json", {"hello": 1})
    with BagReader(bag) as r:
        assert r.topics == {"/b": IMAGE_TYPE} and r.storage == "sqlite3"
    assert json.loads((bag / "annotations.json").read_text()) == {"hello": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]
    assert sorted(p.name for p in bag.iterdir()) == ["annotations.json", "bag.db3", "metadata.yaml"]


def test_writer_argument_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="storage must be one of"):
        BagWriter(tmp_path / "b", storage="rosbag1")
    with pytest.raises(BagError, match="not open"):
        BagWriter(tmp_path / "b").write_image("/a", T0, frame(0))
    with BagWriter(tmp_path / "b") as w:
        with pytest.raises(BagError, match="unknown qos preset 'fast'"):
            w.add_image_topic("/a", qos="fast")
        with pytest.raises(BagError, match="unknown image encoding 'yuv'"):
            w.write_image("/a", T0, frame(0), encoding="yuv")
        with pytest.raises(BagError, match="/a"):
            w.write_image("/a", T0, np.zeros((4, 4, 3), np.float32) * np.nan)


# -- read errors ---------------------------------------------------------------------------------------


def small_bag(path: Path, storage: str = "mcap", n: int = 20) -> Path:
    with BagWriter(path, storage=storage) as w:
        for k in range(n):
            w.write_image("/cam", T0 + k * 10**7, frame(k))
    return path


def test_missing_and_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=f"Bag {tmp_path / 'nope'} does not exist"):
        BagReader(tmp_path / "nope").open()
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="empty has no metadata.yaml"):
        BagReader(tmp_path / "empty").open()


@pytest.mark.parametrize("storage", STORAGES)
def test_truncated_file_is_a_bag_error(tmp_path: Path, storage: str) -> None:
    bag = small_bag(tmp_path / "bag", storage)
    data_file = next(p for p in bag.iterdir() if p.name != "metadata.yaml")
    os.truncate(data_file, data_file.stat().st_size // 2)
    with pytest.raises(BagError, match=str(bag)):
        with BagReader(bag) as r:
            list(r.images(["/cam"]))


def test_missing_topic_and_wrong_type(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        w.write_image("/cam", T0, frame(0))
        w.write_raw("/clock", "rosgraph_msgs/msg/Clock", w.typestore.types["rosgraph_msgs/msg/Clock"](
            clock=w.typestore.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0)), T0)
    with BagReader(bag) as r:
        with pytest.raises(BagError, match=r"topic /gsmini_left/image_raw not found \(topics: \['/cam', '/clock'\]\)"):
            list(r.images(["/cam", "/gsmini_left/image_raw"]))
        with pytest.raises(BagError, match="topic /clock has type rosgraph_msgs/msg/Clock"):
            list(r.images(["/clock"]))


def bad_message_bag(tmp_path: Path, bad: bytes, topic_type: str = IMAGE_TYPE) -> Path:
    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        w.add_topic("/cam", topic_type)
        for k in range(3):
            if topic_type == IMAGE_TYPE:
                good = encode_image_cdr(T0 + k, "", 2, 2, "rgb8", 6, bytes(12))
            else:
                good = encode_compressed_cdr(T0 + k, "", "jpeg", __import__("cv2").imencode(".jpg", frame(k))[1].tobytes())
            w.write_raw("/cam", topic_type, good, T0 + k)
        w.write_raw("/cam", topic_type, bad, T0 + 10)
    return bag


@pytest.mark.parametrize(
    "bad, message",
    [
        (encode_image_cdr(T0, "", 2, 2, "yuv422", 6, bytes(12)), "image encoding 'yuv422' is packed YUV"),
        (encode_image_cdr(T0, "", 2, 3, "rgb8", 6, bytes(12)), "step 6 < width\\*channels"),
        (encode_image_cdr(T0, "", 3, 2, "rgb8", 6, bytes(18))[:-10], "field 'data' needs 18 bytes"),
    ],
)
def test_bad_raw_message_names_bag_topic_index(tmp_path: Path, bad: bytes, message: str) -> None:
    bag = bad_message_bag(tmp_path, bad)
    with BagReader(bag) as r:
        records = list(r.images(["/cam"]))
    for rec in records[:3]:
        rec.decode()
    with pytest.raises(BagError, match=f"{bag}: topic /cam message 3: .*{message}"):
        records[3].decode()


def test_wrong_data_length_names_index(tmp_path: Path, store) -> None:
    t = store.types
    msg = t[IMAGE_TYPE](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=""),
        height=2, width=2, encoding="rgb8", is_bigendian=0, step=6, data=np.zeros(11, np.uint8))
    bag = bad_message_bag(tmp_path, bytes(store.serialize_cdr(msg, IMAGE_TYPE)))
    with BagReader(bag) as r:
        records = list(r.images(["/cam"]))
    with pytest.raises(BagError, match=r"topic /cam message 3: data length 11 != step\*height = 6\*2"):
        records[3].decode()


def test_bad_jpeg_names_index(tmp_path: Path) -> None:
    bag = bad_message_bag(tmp_path, encode_compressed_cdr(T0, "", "jpeg", b"\xff\xd8garbage"), COMPRESSED_IMAGE_TYPE)
    with BagReader(bag) as r:
        records = list(r.images(["/cam"]))
    assert records[2].decode().shape == (24, 32, 3)
    with pytest.raises(BagError, match="topic /cam message 3: could not decode 9 bytes as jpeg"):
        records[3].decode()


def test_truncated_header_names_index(tmp_path: Path) -> None:
    bag = bad_message_bag(tmp_path, b"\x00\x01\x00\x00\x01")
    with BagReader(bag) as r:
        with pytest.raises(BagError, match="topic /cam message 3: 5 bytes is too short"):
            list(r.images(["/cam"]))


# -- info and discovery -------------------------------------------------------------------------------


@pytest.mark.parametrize("storage", STORAGES)
def test_bag_info(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    with BagWriter(bag, storage=storage) as w:
        for k in range(31):
            w.write_image("/rgb", T0 + k * 33_333_333, frame(k), log_time_ns=T0 + k * 33_333_333 + 2_000_000)
        for k in range(26):
            w.write_compressed("/tac", T0 + k * 40_000_000, frame(k))
        w.add_json("annotations.json", {
            "format": "skillformer.annotations", "version": 1, "task": "lamp_replacement", "episode": "ep7",
            "skills": [{"skill": "reach bulb", "progress_type": "continuous", "start_ns": T0,
                        "end_ns": T0 + 500_000_000, "outcome": 1}]})
    info = bag_info(bag)
    assert info["storage"] == storage and info["message_count"] == 57
    assert info["duration_s"] == pytest.approx(1.002, abs=1e-6)
    rows = {row["name"]: row for row in info["topics"]}
    assert rows["/rgb"]["type"] == IMAGE_TYPE and rows["/rgb"]["count"] == 31
    assert rows["/rgb"]["rate_hz"] == pytest.approx(30.0, rel=1e-6)
    assert rows["/tac"]["rate_hz"] == pytest.approx(25.0, rel=1e-6) and rows["/tac"]["stamps_monotonic"]
    assert info["size_bytes"] > 31 * 24 * 32 * 3
    ann = info["annotation"]
    assert ann["task"] == "lamp_replacement" and ann["episode"] == "ep7"
    assert ann["skills"] == [{"skill": "reach bulb", "progress_type": "continuous", "start_ns": T0,
                              "end_ns": T0 + 500_000_000, "duration_s": 0.5, "outcome": 1}]


def test_bag_info_reports_invalid_annotation(tmp_path: Path) -> None:
    bag = small_bag(tmp_path / "bag", n=2)
    (bag / "annotations.json").write_text("{broken")
    assert "Could not parse annotation" in bag_info(bag)["annotation"]["error"]


def test_find_bags(tmp_path: Path) -> None:
    a = small_bag(tmp_path / "root" / "b_second", n=1)
    b = small_bag(tmp_path / "root" / "sub" / "a_first", n=1)
    (tmp_path / "root" / ".b.tmp" / "x").mkdir(parents=True)
    shutil.copy(a / "metadata.yaml", tmp_path / "root" / ".b.tmp" / "x" / "metadata.yaml")
    assert find_bags([tmp_path / "root"]) == [a, b]
    assert find_bags([a, tmp_path / "root"]) == [a, b]
    with pytest.raises(BagError, match="does not exist"):
        find_bags([tmp_path / "nothing"])
    (tmp_path / "plain").mkdir()
    with pytest.raises(BagError, match="neither a rosbag2 directory nor contains one"):
        find_bags([tmp_path / "plain"])
