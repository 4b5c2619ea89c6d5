"""Leap parsing: the lz-string decoder, the three playback formats, WebSocket captures, bad input."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
from lzstring import LZString

from teleop.frames import HandFrame
from teleop.leap import (
    frame_from_dict,
    frame_to_dict,
    load_recording,
    lz_decompress_base64,
    pack_hands,
    read_text,
    write_playback,
    write_stream,
)
from teleop.sources import SourceError

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "leap"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "leap"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/leap/ is absent")
# The README's table of the real recordings: frames (counted), format, hands.
REAL = {
    "pinch-57fps.json.lz": (133, 2.0, {"right"}),
    "pinch.json.lz": (307, 0.1, {"right"}),
    "HandSplay-110fps.json.lz": (288, 1.0, {"right"}),
    "grab.json.lz": (374, 0.1, {"right"}),
    "three-claps.json.lz": (403, 0.1, {"left", "right"}),
}


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


# ------------------------------------------------------------------------------------------ lz-string
def test_lz_decoder_matches_lzstring_on_random_texts():
    rng = random.Random(0)
    alphabet = 'abc{}[]":,. 0123456789-eé€'  # BMP only: lzstring's compressor mangles astral characters
    for n in [1, 2, 3, 10, 100, 1000, 5000]:
        for _ in range(3):
            text = "".join(rng.choice(alphabet) for _ in range(n))
            if rng.random() < 0.5:
                text = text * 3  # repetitive, like JSON
            packed = LZString.compressToBase64(text)
            assert lz_decompress_base64(packed) == LZString.decompressFromBase64(packed) == text


def test_lz_decoder_matches_lzstring_on_a_fixture():
    text = (FIXTURES / "grasp-0.1.json.lz").read_text()
    assert lz_decompress_base64(text) == LZString.decompressFromBase64(text)


@needs_shared
def test_lz_decoder_matches_lzstring_on_a_real_file():
    text = (SHARED / "pinch-57fps.json.lz").read_text()  # the smallest: lzstring takes ~1 s
    assert lz_decompress_base64(text) == LZString.decompressFromBase64(text)


# -------------------------------------------------------------------------------------- formats
def test_fixture_formats_parse_to_the_same_frames():
    a = load_recording(FIXTURES / "grasp-0.1.json.lz")
    b = load_recording(FIXTURES / "grasp-2.json.lz")
    assert (a.format_version, b.format_version) == (0.1, 2.0)
    assert len(a.frames) == len(b.frames) == 80
    pa, pb = pack_hands(a.frames), pack_hands(b.frames)
    np.testing.assert_array_equal(pa.joints, pb.joints)  # format 2: finger type from id % 10
    np.testing.assert_array_equal(pa.timestamp_us, pb.timestamp_us)
    assert 95 < a.fps < 105


def test_plain_json_and_stream_capture(tmp_path):
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    plain = tmp_path / "rec.json"
    plain.write_text(read_text(FIXTURES / "grasp-0.1.json.lz"))
    assert len(load_recording(plain).frames) == 80
    stream = write_stream(tmp_path / "cap.jsonl", rec.frames)
    s = load_recording(stream)
    assert s.kind == "stream" and len(s.frames) == 80
    np.testing.assert_array_equal(pack_hands(s.frames).joints, pack_hands(rec.frames).joints)
    two = load_recording(FIXTURES / "claps-stream.jsonl")
    assert two.sides() == {"left", "right"} and all(len(f.hands) == 2 for f in two.frames)


def test_frame_dict_round_trip():
    f = load_recording(FIXTURES / "grasp-0.1.json.lz").frames[10]
    g, dropped = frame_from_dict(frame_to_dict(f))
    assert dropped == 0 and g.timestamp_us == f.timestamp_us
    np.testing.assert_array_equal(pack_hands([g]).joints, pack_hands([f]).joints)


def test_stream_skips_events_and_blank_lines(tmp_path):
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    lines = [json.dumps({"version": 6}), json.dumps({"event": {"type": "deviceConnect"}}), ""]
    lines += [json.dumps(frame_to_dict(f)) for f in rec.frames[:5]]
    p = tmp_path / "cap.jsonl"
    p.write_text("\n".join(lines) + "\n")
    assert len(load_recording(p).frames) == 5


# ----------------------------------------------------------------------------------------- bad input
def test_truncated_lz(tmp_path):
    text = (FIXTURES / "grasp-0.1.json.lz").read_text()
    p = tmp_path / "cut.json.lz"
    p.write_text(text[: len(text) // 2])
    with pytest.raises(SourceError) as e:
        load_recording(p)
    assert str(p) in one_line(e) and "truncated" in str(e.value)


def test_every_cut_of_an_lz_text_is_an_error_not_a_crash():
    text = LZString.compressToBase64(json.dumps({"frames": list(range(300))}))
    for cut in range(1, len(text), 7):
        with pytest.raises(ValueError):  # LZDecodeError: truncated (or a bad reference)
            lz_decompress_base64(text[:cut])


def test_not_base64(tmp_path):
    p = tmp_path / "junk.json.lz"
    p.write_text("this is not *** base64")
    with pytest.raises(SourceError) as e:
        load_recording(p)
    assert "base64" in one_line(e)


def test_invalid_json(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{"metadata": {"formatVersion": 1}, "frames": [ {"id": 1,, } ]}')
    with pytest.raises(SourceError) as e:
        load_recording(p)
    assert str(p) in one_line(e) and "invalid JSON at line 1" in str(e.value)
    q = tmp_path / "bad.jsonl"
    q.write_text('{"version": 6}\n{"id": 1, "timestamp": 5, "hands": []}\n{"id": 2, "timest\n')
    with pytest.raises(SourceError) as e:
        load_recording(q)
    assert "invalid JSON at line 3" in one_line(e)


def test_unknown_format_version(tmp_path):
    p = tmp_path / "v9.json"
    p.write_text(json.dumps({"metadata": {"formatVersion": 9}, "frames": []}))
    with pytest.raises(SourceError) as e:
        load_recording(p)
    assert "unknown leapjs-playback format version 9" in one_line(e) and str(p) in str(e.value)


def test_unknown_protocol_version(tmp_path):
    p = tmp_path / "v5.jsonl"
    p.write_text('{"version": 5}\n{"id": 1, "timestamp": 5, "hands": []}\n')
    with pytest.raises(SourceError) as e:
        load_recording(p)
    assert "protocol version 5" in one_line(e)


def test_no_hands_at_all(tmp_path):
    frames = [HandFrame(i * 10_000, ()) for i in range(5)]
    p = write_playback(tmp_path / "empty.json.lz", frames)
    with pytest.raises(SourceError) as e:
        load_recording(p)
    assert "no hands in any of the 5 frames" in one_line(e) and str(p) in str(e.value)


def test_nan_positions_drop_the_hand_per_frame(tmp_path):
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    dicts = [frame_to_dict(f) for f in rec.frames[:10]]
    dicts[3]["hands"][0]["palmPosition"][1] = None  # JSON.stringify(NaN) -> null
    dicts[6]["pointables"][2]["tipPosition"][0] = float("nan")
    p = tmp_path / "nan.json"
    p.write_text(json.dumps({"metadata": {"formatVersion": 1}, "frames": dicts}))
    r = load_recording(p)
    assert r.nan_frames == 2 and len(r.frames) == 10
    assert r.frames[3].hands == () and r.frames[6].hands == () and len(r.frames[5].hands) == 1
    for d in dicts:
        d["hands"][0]["palmNormal"][0] = None
    p.write_text(json.dumps({"metadata": {"formatVersion": 1}, "frames": dicts}))
    with pytest.raises(SourceError) as e:
        load_recording(p)
    assert "NaN" in one_line(e)


def test_missing_file():
    with pytest.raises(SourceError) as e:
        load_recording("/nonexistent/rec.json.lz")
    assert "no such file" in one_line(e)


# ------------------------------------------------------------------------------------- real files
@needs_shared
@pytest.mark.parametrize("name", sorted(REAL))
def test_real_recordings_parse(name):
    frames, version, sides = REAL[name]
    rec = load_recording(SHARED / name)
    assert len(rec.frames) == frames  # counted, not metadata.frames (stale in pinch-57fps)
    assert rec.format_version == version and rec.sides() == sides and rec.nan_frames == 0
    ts = np.array([f.timestamp_us for f in rec.frames])
    assert (np.diff(ts) > 0).all()
    for side in sides:
        a = pack_hands(rec.frames, side)
        assert np.isfinite(a.joints[:, :, 1:]).all()
    has_carp = np.isfinite(pack_hands(rec.frames).joints[:, 1:, 0]).all()
    assert has_carp == (name == "pinch-57fps.json.lz")
