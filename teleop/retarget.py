"""Analytic retargeting: a Leap hand skeleton -> the 24 Shadow joints (JOINT_NAMES order, radians).

Everything is computed from bone directions in the Shadow palm frame, whose axes are the Gymnasium hand
model's palm axes: x toward the index/thumb side, y out of the back of the hand (the palm faces -y), z
along the fingers. From the Leap hand basis (y = -palmNormal, z = -direction, x toward the pinky) that is
x_s = y × z_s, y_s = -palmNormal, z_s = direction; a left hand gets x_s negated (the mirror), so a left hand
drives the right Shadow hand as its mirror image and every later formula is side-free.

Each joint inverts the Shadow model's own chain (axes from the kinematic table), so a skeleton generated
with that chain comes back unchanged (tests/test_retarget.py):
- fingers: abduction is the proximal bone's angle in the palm plane, exact up to J2 = 1.41 rad and then
  blended into parallel fingers (Shadow J3 = 0) by J2 = 1.54 rad, as the bone comes to point along the palm
  normal where the angle is undefined (`_spread`); MCP flexion its elevation out of the knuckle frame (the
  metacarpal, carp→mcp, or the palm's z where the file lacks carpPosition), past 90° where the bone points
  back; PIP and DIP flexion the bends between consecutive bones, signed by the finger's lateral axis
  (projected onto a bone basis x row where the file has bases). The Shadow hand couples J0 = J1, so both
  get (PIP + DIP) / 2: the summed distal flexion, which puts the fingertip where the human's is, is kept.
  Round trip (tests/test_retarget.py): within 1e-9 rad everywhere inside the limits with J2 <= 1.4, except
  LFJ4 (below) and THJ4/THJ2/THJ1 for THJ3 < asin(0.3) (the thumb, below).
- the thumb: the Leap thumb's proximal bone (anatomically the metacarpal) in the thumb-base frame (the palm
  frame turned 45° about y, as `thbase` is) gives THJ3 (polar angle) and THJ4 (azimuth, faded to 0 as
  sin THJ3 < 0.3: at THJ3 = 0 THJ4 turns the bone about itself); the next bone in the frame those clipped
  joints reach gives THJ2/THJ1; THJ0 is the interphalangeal bend.
- the wrist: palm = forearm · Ry(WRJ1) · Rx(WRJ0), inverted from the forearm direction (elbow→wrist, or the
  arm basis) seen from the palm; 0 without arm data.
`human_to_robot` then maps human ranges onto the Shadow's where they differ (the abduction joints; LFJ4,
unobservable with Leap's rigid palm, follows a grasp synergy).

Then: hold the last valid value where bones are missing or NaN, subtract calibration offsets, clip to the
joint limits, and low-pass y += α (x - y) with α given at 100 Hz input and rescaled per frame interval
(α_dt = 1 - (1 - α)^(dt / 10 ms)), so the cut-off frequency does not depend on the device's frame rate.

`retarget_batch` is the vectorised path (whole recordings); `Retargeter` the per-frame live path. Both run
the same array code (`raw_joint_angles`), so they agree to the bit on the same frames.
"""

from __future__ import annotations

import time

import numpy as np

from shadowhand_env.joints import JOINT_HIGH, JOINT_INDEX, JOINT_LOW, N_JOINTS
from teleop.errors import SourceError
from teleop.frames import Hand, HandFrame, JointFrame
from teleop.joint_stream import write_joint_stream
from teleop.leap import HandArrays, load_recording, pack_hands

REFERENCE_DT_US = 10_000  # α is specified for 100 Hz input
DEFAULT_ALPHA = 0.2
THUMB_BASE_ANGLE = 0.785  # `thbase` is the palm frame turned by this about y (kinematic table)

_FINGERS = ("FF", "MF", "RF", "LF")
_J = JOINT_INDEX
_IDX_J3 = np.array([_J[f + "J3"] for f in _FINGERS])
_IDX_J2 = np.array([_J[f + "J2"] for f in _FINGERS])
_IDX_J1 = np.array([_J[f + "J1"] for f in _FINGERS])
_IDX_J0 = np.array([_J[f + "J0"] for f in _FINGERS])
_TH = {n: _J[n] for n in ("THJ4", "THJ3", "THJ2", "THJ1", "THJ0")}

_c, _s = np.cos(THUMB_BASE_ANGLE), np.sin(THUMB_BASE_ANGLE)
R_THUMB_BASE = np.array([[_c, 0.0, _s], [0.0, 1.0, 0.0], [-_s, 0.0, _c]])  # columns: thbase axes in palm
CUP_GAIN = 0.5
# |cos J2| (the proximal bone's length in the palm plane) below which the finger abduction is fully held at
# parallel fingers, and above which it is measured as it is (`_spread`): J2 = 1.54 and 1.41 rad.
SPREAD_FADE = (0.03, 0.16)
# Human abduction (proximal bone in the palm plane, rad, + toward the thumb) from fingers held together flat
# to spread wide, as the Leap reports it (measured on the leapjs-playback HandSplay and grab recordings).
# The Shadow's fingers are parallel at J3 = 0 and each spreads ±0.349, while a human middle finger moves
# a quarter of what the little finger does: each finger's range is mapped linearly onto its J3 range.
HUMAN_ABDUCTION_RANGE: dict[str, tuple[float, float]] = {
    "FF": (-0.26, 0.22), "MF": (-0.27, -0.05), "RF": (-0.35, -0.04), "LF": (-0.91, -0.03),
}  # fmt: skip
NEUTRAL = np.clip(np.zeros(N_JOINTS), JOINT_LOW, JOINT_HIGH)

_GAIN, _BIAS = np.ones(N_JOINTS), np.zeros(N_JOINTS)
for _f, (_lo, _hi) in HUMAN_ABDUCTION_RANGE.items():
    _i = _J[_f + "J3"]
    _GAIN[_i] = (JOINT_HIGH[_i] - JOINT_LOW[_i]) / (_hi - _lo)
    _BIAS[_i] = JOINT_LOW[_i] - _lo * _GAIN[_i]


def human_to_robot(q: np.ndarray) -> np.ndarray:
    """Human joint angles (`raw_joint_angles`) -> Shadow joint angles: the per-joint range map (only the
    abduction joints differ; flexion angles carry over as they are)."""
    return q * _GAIN + _BIAS


def robot_to_human(q: np.ndarray) -> np.ndarray:
    """Inverse of `human_to_robot` (the synthetic hand model poses a human hand from Shadow angles)."""
    return (np.asarray(q, float) - _BIAS) / _GAIN


_NEUTRAL_HUMAN = robot_to_human(NEUTRAL)  # the human pose that maps onto NEUTRAL
_SPREAD_NEUTRAL = _NEUTRAL_HUMAN[_IDX_J3]  # human abduction of parallel fingers (Shadow J3 = 0)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-9, v / n, np.nan)


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross for (..., 3) arrays, several times faster on the small arrays of the live path."""
    a, b = np.broadcast_arrays(a, b)
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _rot(axis: str, angle: np.ndarray) -> np.ndarray:
    """Batched rotation matrices (..., 3, 3) about a coordinate axis."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    out = np.zeros(np.shape(angle) + (3, 3))
    k = 3 - i - j
    out[..., k, k] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def palm_basis(palm_normal: np.ndarray, direction: np.ndarray, side: str) -> np.ndarray:
    """(N, 3, 3) rows x_s, y_s, z_s of the Shadow palm frame in Leap coordinates (a left hand mirrored)."""
    y = _unit(-palm_normal)
    z = _unit(direction - _dot(direction, y)[..., None] * y)
    x = _cross(y, z)
    if side == "left":
        x = -x
    return np.stack([x, y, z], -2)


def _flex(u, v, axis):
    """Signed angle from bone u to bone v about `axis` (positive = toward the palm for a lateral axis)."""
    return np.arctan2(_dot(_cross(u, v), axis), _dot(u, v))


def _hinge(u, v, axis):
    """The angle from bone u to bone v, signed by `axis`: a hinge's bend whatever plane it is in, so a
    lateral axis that is only roughly right (the held spread near 90° MCP flexion) gives it exactly."""
    c = _cross(u, v)
    return np.arctan2(np.copysign(np.sqrt(_dot(c, c)), _dot(c, axis)), _dot(u, v))


def _lateral_from_bases(bases_s: np.ndarray, ref: np.ndarray, bone: np.ndarray) -> np.ndarray:
    """Bone basis x rows (palm coords) made perpendicular to `bone` and signed like `ref`; NaN if absent."""
    x = bases_s - _dot(bases_s, bone)[..., None] * bone
    x = _unit(x)
    sign = np.where(_dot(x, ref) < 0, -1.0, 1.0)[..., None]
    return x * sign


def _spread(dx: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Abduction (human, rad) of proximal bones with components dx (lateral) and dz (along the palm).

    The finger chain is Ry(J3) Rx(J2), so (dx, dz) = cos J2 (sin J3, cos J3) and atan2 inverts it exactly
    (with both negated past 90° flexion, where cos J2 < 0). It is ill-conditioned as |cos J2| -> 0: a bone
    direction error e turns into an abduction error e / |cos J2|. So between J2 = 1.41 rad (|cos J2| =
    SPREAD_FADE[1]; the inverse is exact up to there) and 1.54 rad (SPREAD_FADE[0]) the estimate is
    blended (smoothstep in |cos J2|) into the abduction that maps onto Shadow J3 = 0, fingers parallel.
    """
    sgn = np.where(dz < 0.0, -1.0, 1.0)
    est = np.arctan2(sgn * dx, sgn * dz)
    lo, hi = SPREAD_FADE
    w = np.clip((np.hypot(dx, dz) - lo) / (hi - lo), 0.0, 1.0)
    w = w * w * (3.0 - 2.0 * w)
    return _SPREAD_NEUTRAL + w * (est - _SPREAD_NEUTRAL)


def raw_joint_angles(a: HandArrays) -> np.ndarray:
    """(N, 24) unfiltered, unclipped joint angles; NaN where the frame lacks the hand or the bones."""
    n = a.n_frames
    q = np.full((n, N_JOINTS), np.nan)
    if n == 0:
        return q
    B = palm_basis(a.palm_normal, a.direction, a.side)  # (N, 3, 3)
    bones = np.diff(a.joints, axis=2)  # (N, 5, 4, 3): metacarpal, proximal, intermediate, distal
    bones_s = _unit(np.einsum("nij,nfkj->nfki", B, bones))
    have_bases = bool(np.isfinite(a.bases[:, 1:, :, 0, 0]).any())
    bx = np.einsum("nij,nfkj->nfki", B, a.bases[..., 0, :]) if have_bases else None  # bone x rows

    # ---- fingers (index .. little)
    zp = np.array([0.0, 0.0, 1.0])
    yp = np.array([0.0, 1.0, 0.0])
    meta = bones_s[:, 1:, 0]
    meta = np.where(np.isfinite(meta).all(-1, keepdims=True), meta, zp)  # no carp: along the palm
    x_m = _unit(_cross(yp, meta))
    if have_bases:
        xb = _lateral_from_bases(bx[:, 1:, 0], x_m, meta)
        x_m = np.where(np.isfinite(xb).all(-1, keepdims=True), xb, x_m)
    y_m = _cross(meta, x_m)
    prox, mid, dist = bones_s[:, 1:, 1], bones_s[:, 1:, 2], bones_s[:, 1:, 3]
    # abduction: the proximal bone's angle in the palm plane (held near 90° flexion, see `_spread`)
    abduct = _spread(prox[..., 0], prox[..., 2])
    # MCP flexion: the proximal bone's elevation out of the knuckle (metacarpal) frame
    dx, dy, dz = _dot(prox, x_m), _dot(prox, y_m), _dot(prox, meta)
    mcp = np.arctan2(-dy, np.copysign(np.hypot(dx, dz), dz))  # past 90° when the bone points back
    sa = _spread(dx, dz)[..., None]  # the same abduction in the knuckle frame
    lat = _unit(np.cos(sa) * x_m - np.sin(sa) * meta)  # lateral axis of the proximal bone (J1/J0 hinge)
    pip = _hinge(prox, mid, lat)
    dip = _hinge(mid, dist, lat)
    if have_bases:  # about the bone bases' own lateral axes where the file has them
        lb = _lateral_from_bases(bx[:, 1:, 2], lat, mid)
        pip = np.where(np.isfinite(lb).all(-1), _flex(prox, mid, lb), pip)
        lb = _lateral_from_bases(bx[:, 1:, 3], lat, dist)
        dip = np.where(np.isfinite(lb).all(-1), _flex(mid, dist, lb), dip)
    distal = 0.5 * (pip + dip)  # coupled J1 = J0 keeps the summed flexion
    q[:, _IDX_J3] = abduct
    q[:, _IDX_J2] = mcp
    q[:, _IDX_J1] = distal
    q[:, _IDX_J0] = distal
    # little-finger cup: Leap's palm is rigid (its metacarpals never move against the palm in any of the
    # sample recordings), so the arch is unobservable; it follows the little finger's MCP flexion, the
    # synergy of a human power grasp.
    q[:, _J["LFJ4"]] = CUP_GAIN * np.maximum(mcp[:, 3], 0.0)

    # ---- thumb, in the thumb-base frame
    t1, t2, t3 = bones_s[:, 0, 1], bones_s[:, 0, 2], bones_s[:, 0, 3]
    d = t1 @ R_THUMB_BASE  # = R_tb^T t1
    th3 = np.arccos(np.clip(d[:, 2], -1.0, 1.0))
    th4 = np.arctan2(-d[:, 0], -d[:, 1]) * np.clip(np.sin(th3) / 0.3, 0.0, 1.0)
    th3c = np.clip(np.nan_to_num(th3), JOINT_LOW[_TH["THJ3"]], JOINT_HIGH[_TH["THJ3"]])
    th4c = np.clip(np.nan_to_num(th4), JOINT_LOW[_TH["THJ4"]], JOINT_HIGH[_TH["THJ4"]])
    R1 = R_THUMB_BASE @ _rot("z", -th4c) @ _rot("x", th3c)  # the frame the robot's clipped joints reach
    d2 = np.einsum("nji,nj->ni", R1, t2)
    th1 = np.arcsin(np.clip(d2[:, 0], -1.0, 1.0))
    th2 = np.arctan2(-d2[:, 1], d2[:, 2])
    # the interphalangeal joint is a hinge that only flexes: its bend, whatever plane Leap puts it in
    th0 = -np.arccos(np.clip(_dot(t2, t3), -1.0, 1.0))
    bad_thumb = ~(np.isfinite(t1).all(-1) & np.isfinite(t2).all(-1) & np.isfinite(t3).all(-1))
    for name, val in (("THJ4", th4), ("THJ3", th3), ("THJ2", th2), ("THJ1", th1), ("THJ0", th0)):
        q[:, _TH[name]] = np.where(bad_thumb, np.nan, val)

    # ---- wrist: forearm direction seen from the palm (0 without arm data)
    arm = _unit(a.wrist - a.elbow)
    arm = np.where(np.isfinite(arm).all(-1, keepdims=True), arm, -a.arm_basis[:, 2])
    f = np.einsum("nij,nj->ni", B, arm)
    ok = np.isfinite(f).all(-1)
    # palm = forearm · Ry(WRJ1) · Rx(WRJ0), so the forearm axis in the palm frame is Rx(-WRJ0) Ry(-WRJ1) z
    # = (-sin WRJ1, cos WRJ1 sin WRJ0, cos WRJ1 cos WRJ0)
    q[:, _J["WRJ0"]] = np.where(ok, np.arctan2(f[:, 1], f[:, 2]), 0.0)
    q[:, _J["WRJ1"]] = np.where(ok, np.arctan2(-f[:, 0], np.hypot(f[:, 1], f[:, 2])), 0.0)

    q[~a.present] = np.nan
    return q


def hold_last(q: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
    """Forward-fill NaN entries per joint with the last valid value (`initial`, else 0, before any)."""
    q = np.array(q, dtype=float, copy=True)
    start = np.zeros(q.shape[1]) if initial is None else np.asarray(initial, float)
    bad = ~np.isfinite(q)
    if not bad.any():
        return q
    q = np.vstack([start[None], q])
    bad = np.vstack([np.zeros((1, q.shape[1]), bool), bad])
    idx = np.where(~bad, np.arange(len(q))[:, None], 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    return q[idx, np.arange(q.shape[1])][1:]


def frame_alphas(timestamp_us: np.ndarray, alpha: float) -> np.ndarray:
    """Per-frame smoothing factors: α at 100 Hz, rescaled to each frame's interval."""
    dt = np.diff(np.asarray(timestamp_us, dtype=float), prepend=np.nan)
    dt = np.where(np.isfinite(dt) & (dt > 0), dt, REFERENCE_DT_US)
    return 1.0 - (1.0 - alpha) ** (dt / REFERENCE_DT_US)


def _as_arrays(data, side: str) -> HandArrays:
    if isinstance(data, HandArrays):
        return data
    if isinstance(data, (HandFrame, Hand)):
        data = [data]
    return pack_hands(data, side)


def calibrate(data, side: str = "right", start: int = 0, stop: int | None = None, neutral=None) -> np.ndarray:
    """Offsets (24,) that map the median pose of frames [start, stop) (the user holding a flat, neutral
    hand) onto `neutral` (default: the Shadow zero pose). Pass them as `offsets=` to the retargeters."""
    q = human_to_robot(raw_joint_angles(_as_arrays(data, side))[start:stop])
    if not np.isfinite(q).any():
        raise ValueError("calibration segment has no valid hand frames")
    with np.errstate(all="ignore"):
        med = np.nanmedian(q, axis=0)
    target = NEUTRAL if neutral is None else np.asarray(neutral, float)
    return np.nan_to_num(med - target)


def retarget_batch(
    data, side: str = "right", alpha: float = DEFAULT_ALPHA, offsets=None, smooth: bool = True
) -> np.ndarray:
    """HandArrays or a sequence of HandFrames -> (N, 24) joint targets, filtered and inside the limits."""
    a = _as_arrays(data, side)
    q = human_to_robot(hold_last(raw_joint_angles(a), initial=_NEUTRAL_HUMAN))
    if offsets is not None:
        q = q - np.asarray(offsets, float)
    q = np.clip(q, JOINT_LOW, JOINT_HIGH)
    if smooth and alpha < 1.0 and len(q) > 1:
        al = frame_alphas(a.timestamp_us, alpha)
        y = q[0].copy()
        for k in range(1, len(q)):
            y += al[k] * (q[k] - y)
            q[k] = y
    return q


class Retargeter:
    """The live path: one frame at a time, with the filter and the held pose as state (< 1 ms a frame)."""

    def __init__(self, side: str = "right", alpha: float = DEFAULT_ALPHA, offsets=None, smooth: bool = True):
        self.side, self.alpha, self.smooth = side, float(alpha), smooth
        self.offsets = None if offsets is None else np.asarray(offsets, float)
        self.reset()

    def reset(self) -> None:
        self._last_raw = _NEUTRAL_HUMAN.copy()
        self._y: np.ndarray | None = None
        self._t: int | None = None

    def __call__(self, frame: HandFrame | Hand | HandArrays, timestamp_us: int | None = None) -> np.ndarray:
        a = _as_arrays(frame, self.side)
        t = int(a.timestamp_us[0]) if timestamp_us is None else int(timestamp_us)
        raw = raw_joint_angles(a)[0]
        ok = np.isfinite(raw)
        raw[~ok] = self._last_raw[~ok]
        self._last_raw = raw
        x = human_to_robot(raw)
        if self.offsets is not None:
            x = x - self.offsets
        x = np.clip(x, JOINT_LOW, JOINT_HIGH)
        if self._y is None or not self.smooth or self.alpha >= 1.0:
            self._y = x
        else:
            dt = t - self._t if self._t is not None and t > self._t else REFERENCE_DT_US
            self._y = self._y + (1.0 - (1.0 - self.alpha) ** (dt / REFERENCE_DT_US)) * (x - self._y)
        self._t = t
        return self._y.copy()

    def joint_frame(self, frame: HandFrame) -> JointFrame:
        return JointFrame(timestamp_us=frame.timestamp_us, positions=self(frame))


def retarget_file(
    path, out, hand: str = "right", alpha: float = DEFAULT_ALPHA, calibrate_frames: int = 0, progress=None
) -> dict:
    """A Leap recording (any format `teleop.leap` reads) -> a joint-stream file (atomic write).

    Timestamps in the output are µs since the recording's first frame. `calibrate_frames` > 0 takes the
    first that many frames as the neutral-pose segment. Returns a summary dict (also what the CLI prints).
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    rec = load_recording(path, keep_raw=False)
    say(f"read {len(rec.frames)} frames ({rec.kind}, format {rec.format_version}) from {path}")
    if hand not in rec.sides():
        seen = ", ".join(sorted(rec.sides())) or "none"
        raise SourceError(f"{path}: no {hand} hand in the recording (hands seen: {seen})")
    arrays = pack_hands(rec.frames, hand)
    offsets = calibrate(arrays, hand, 0, calibrate_frames) if calibrate_frames > 0 else None
    q = retarget_batch(arrays, hand, alpha=alpha, offsets=offsets)
    ts = arrays.timestamp_us - arrays.timestamp_us[0]
    frames = [JointFrame(int(t), q[i]) for i, t in enumerate(ts)]
    write_joint_stream(out, frames)
    summary = {
        "input": str(path),
        "output": str(out),
        "hand": hand,
        "frames": len(frames),
        "missing_hand": int((~arrays.present).sum()),
        "nan_frames": rec.nan_frames,
        "fps": round(rec.fps, 2),
        "duration_s": round(float(ts[-1]) / 1e6, 3) if len(ts) else 0.0,
        "seconds": round(time.perf_counter() - t0, 3),
    }
    say(
        f"wrote {summary['frames']} frames ({summary['duration_s']} s at {summary['fps']} fps, "
        f"{summary['missing_hand']} without the {hand} hand) to {out}"
    )
    return summary
