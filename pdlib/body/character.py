"""The parametric humanoid: the paper's 10 body parameters (Sec. 5.1) and its MuJoCo model.

The reference character ``A`` is the DeepMimic humanoid shipped in ``pybullet_data/humanoid/
humanoid.urdf`` (Peng et al. 2018): 15 bodies, 45 kg, 1.619 m from sole to crown. The URDF is
y-up and written at 4x scale (pybullet loads it with ``globalScaling=0.25``); every number
below is that URDF's, times 0.25, rotated to MuJoCo's z-up frame:
x forward, y to the character's left, z up. ``(x, y, z)_urdf -> (x, -z, y)_mujoco``.

The 10 parameters (paper Sec. 5.1)::

    height          sole to crown                         metres     [1.40, 2.00]
    head            neck joint to crown                   of height  [0.10, 0.30]
    torso           pelvis (hip) joint to neck joint      of height  [0.20, 0.40]
    thigh           hip to knee                           of height  [0.18, 0.36]
    shin            knee to ankle                         of height  [0.18, 0.36]
    heel            ankle to sole                         of height  [0.02, 0.10]
    shoulder_width  between the two shoulder joints       metres     [0.24, 0.60]
    upper_arm       shoulder to elbow                     metres     [0.16, 0.45]
    lower_arm       elbow to wrist                        metres     [0.16, 0.45]
    hip_width       between the two hip joints            metres     [0.10, 0.32]

The five fractions divide the height into sections, so they must sum to 1 (within 1e-3);
:meth:`Morphology.normalized` rescales them for you (the sliders in the notebooks use it).

Physics follows the body (paper: "the change in dimension leads to a change in ... mass
distribution, joint torque, and collision geometry"):

* every segment's length follows its parameter, its thickness follows ``height`` (the head
  sphere follows the head length);
* each body keeps the density it has on ``A`` (its URDF mass over its collision volume), so mass
  follows volume; MuJoCo derives the inertia from the geometry;
* PD gains, damping and torque limits are DeepMimic's, multiplied by
  ``max(M/M_A * H/H_A, subtree factor)`` -- the torque to hold a body up grows with mass times
  length.

``build_mjcf(morph, terrain)`` returns the MJCF text: a free root, 28 hinges (three for each
URDF ball joint, one for each knee and elbow), 28 position actuators, and the ground.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from pdlib.body.terrain import Terrain

####################################################################################################
# Names: bodies, joints, hinge order
####################################################################################################

# The 15 bodies, in MuJoCo's tree order (body ids 1..15; 0 is the world). URDF link names.
BODY_NAMES: tuple[str, ...] = (
    "root", "chest", "neck",
    "right_shoulder", "right_elbow", "right_wrist",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_hip", "right_knee", "right_ankle",
    "left_hip", "left_knee", "left_ankle",
)  # fmt: skip
FOOT_BODIES = ("right_ankle", "left_ankle")
HAND_BODIES = ("right_wrist", "left_wrist")

# URDF ball joints become three hinges each. The order is intrinsic (MuJoCo applies the joints
# of a body one after the other in the body's frame): R = R_a(q0) R_b(q1) R_c(q2). It is chosen
# so that the middle hinge, where the decomposition is singular at +-90 deg, is the one that
# moves least in the clips: side bend / abduction for spine, hips, ankles; twist for shoulders.
BALL_ORDER: dict[str, str] = {
    "chest": "yxz", "neck": "yxz",
    "right_shoulder": "xzy", "left_shoulder": "xzy",
    "right_hip": "yxz", "left_hip": "yxz",
    "right_ankle": "yxz", "left_ankle": "yxz",
}  # fmt: skip
# Knees and elbows: one hinge about -y (the URDF's +z), with the URDF's range (radians).
HINGE_RANGE: dict[str, tuple[float, float]] = {
    "right_knee": (-3.14, 0.0), "left_knee": (-3.14, 0.0),
    "right_elbow": (0.0, 3.14), "left_elbow": (0.0, 3.14),
}  # fmt: skip
_AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


def _joint_names() -> tuple[str, ...]:
    names = []
    for b in BODY_NAMES:
        if b in BALL_ORDER:
            names += [f"{b}_{a}" for a in BALL_ORDER[b]]
        elif b in HINGE_RANGE:
            names.append(b)
    return tuple(names)


JOINT_NAMES: tuple[str, ...] = _joint_names()  # the 28 hinges, in qpos / actuator order
NUM_DOF = len(JOINT_NAMES)
assert NUM_DOF == 28 and len(BODY_NAMES) == 15

####################################################################################################
# The reference character A, from the URDF (metres, z-up)
####################################################################################################

_S = 0.25  # pybullet's globalScaling for humanoid.urdf
_REF = dict(
    root_to_chest=0.944604 * _S,
    chest_to_neck=0.895576 * _S,
    neck_to_head_centre=0.700000 * _S,
    head_radius=0.410000 * _S,
    thigh=1.686184 * _S,
    shin=1.639480 * _S,
    heel=0.05,  # ankle to sole: box centre 0.09*S below the ankle, half height 0.11*S
    foot_top=0.005,  # top of the foot box above the ankle joint
    hip_half=0.339548 * _S,
    shoulder_back=-0.096200 * _S,
    shoulder_up=0.974000 * _S,
    shoulder_half=0.732440 * _S,
    upper_arm=1.099152 * _S,
    lower_arm=1.035788 * _S,
)
# (mass kg, URDF) and collision geometry of A, as (kind, radius, centre along the segment)
_MASS = {
    "root": 6.0, "chest": 14.0, "neck": 2.0,
    "right_shoulder": 1.5, "right_elbow": 1.0, "right_wrist": 0.5,
    "left_shoulder": 1.5, "left_elbow": 1.0, "left_wrist": 0.5,
    "right_hip": 4.5, "right_knee": 3.0, "right_ankle": 1.0,
    "left_hip": 4.5, "left_knee": 3.0, "left_ankle": 1.0,
}  # fmt: skip
_GEOM_A = {  # capsules: (radius, start, end) along -z of the body, in metres, for A
    "root": ("sphere", 0.36 * _S, 0.28 * _S),
    "chest": ("sphere", 0.44 * _S, 0.48 * _S),
    "hip": ("capsule", 0.22 * _S, (0.84 - 0.60) * _S, (0.84 + 0.60) * _S),
    "knee": ("capsule", 0.20 * _S, (0.80 - 0.62) * _S, (0.80 + 0.62) * _S),
    "shoulder": ("capsule", 0.18 * _S, (0.56 - 0.36) * _S, (0.56 + 0.36) * _S),
    "elbow": ("capsule", 0.16 * _S, (0.48 - 0.27) * _S, (0.48 + 0.27) * _S),
    "wrist": ("sphere", 0.16 * _S, 0.0),
    "foot": (0.708 * _S, 0.36 * _S, 0.18 * _S),  # box length (x), width (y), forward offset
}
# DeepMimic's PD gains (Nm/rad, Nms/rad) and torque limits (Nm) for the humanoid.
_KP = {"chest": 1000, "neck": 100, "hip": 500, "knee": 500, "ankle": 400, "shoulder": 400, "elbow": 300}
_KD = {k: v / 10 for k, v in _KP.items()}
_TORQUE = {"chest": 200, "neck": 50, "hip": 200, "knee": 150, "ankle": 90, "shoulder": 100, "elbow": 60}

H_A = (
    _REF["heel"] + _REF["shin"] + _REF["thigh"] + _REF["root_to_chest"] + _REF["chest_to_neck"]
    + _REF["neck_to_head_centre"] + _REF["head_radius"]
)  # fmt: skip  # 1.619 m
MASS_A = sum(_MASS.values())  # 45 kg

####################################################################################################
# Morphology: the 10 parameters
####################################################################################################


def _param(default: float, lo: float, hi: float, doc: str):
    return field(default=default, metadata={"range": (lo, hi), "doc": doc})


FRACTIONS = ("head", "torso", "thigh", "shin", "heel")


@dataclass(frozen=True)
class Morphology:
    """A character's body: the paper's 10 parameters (Sec. 5.1). Defaults are character A."""

    height: float = _param(round(H_A, 5), 1.40, 2.00, "sole to crown, metres")
    head: float = _param(round((_REF["neck_to_head_centre"] + _REF["head_radius"]) / H_A, 5), 0.10, 0.30,
                         "neck joint to crown, fraction of height")  # fmt: skip
    torso: float = _param(round((_REF["root_to_chest"] + _REF["chest_to_neck"]) / H_A, 5), 0.20, 0.40,
                          "hip joint to neck joint, fraction of height")  # fmt: skip
    thigh: float = _param(round(_REF["thigh"] / H_A, 5), 0.18, 0.36, "hip to knee, fraction of height")
    shin: float = _param(round(_REF["shin"] / H_A, 5), 0.18, 0.36, "knee to ankle, fraction of height")
    heel: float = _param(round(_REF["heel"] / H_A, 5), 0.02, 0.10, "ankle to sole, fraction of height")
    shoulder_width: float = _param(round(2 * _REF["shoulder_half"], 5), 0.24, 0.60,
                                   "between the shoulder joints, metres")  # fmt: skip
    upper_arm: float = _param(round(_REF["upper_arm"], 5), 0.16, 0.45, "shoulder to elbow, metres")
    lower_arm: float = _param(round(_REF["lower_arm"], 5), 0.16, 0.45, "elbow to wrist, metres")
    hip_width: float = _param(round(2 * _REF["hip_half"], 5), 0.10, 0.32, "between the hip joints, metres")

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi = f.metadata["range"]
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"Morphology.{f.name} must be a finite number, got {v!r}")
            if not lo <= v <= hi:
                raise ValueError(
                    f"Morphology.{f.name}={v} is out of range [{lo}, {hi}] ({f.metadata['doc']})"
                )
        s = sum(getattr(self, k) for k in FRACTIONS)
        if abs(s - 1.0) > 1e-3:
            raise ValueError(
                f"Morphology fractions head+torso+thigh+shin+heel must sum to 1, got {s:.4f}; "
                "use Morphology.normalized(...) to rescale them"
            )

    # ---------------------------------------------------------------------------------------
    @classmethod
    def ranges(cls) -> dict[str, tuple[float, float]]:
        """``{name: (low, high)}`` for the 10 parameters, in field order."""
        return {f.name: f.metadata["range"] for f in fields(cls)}

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def normalized(cls, **kw) -> "Morphology":
        """Like the constructor, but the five height fractions are rescaled to sum to 1."""
        d = dataclasses.asdict(cls())
        d.update(kw)
        s = sum(d[k] for k in FRACTIONS)
        for k in FRACTIONS:
            d[k] = d[k] / s
        return cls(**d)

    @classmethod
    def from_array(cls, x) -> "Morphology":
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (10,):
            raise ValueError(f"a morphology is 10 numbers ({', '.join(cls.names())}), got shape {x.shape}")
        return cls(**dict(zip(cls.names(), map(float, x))))

    def to_array(self) -> np.ndarray:
        """The 10 parameters as float64, in field order."""
        return np.array([getattr(self, k) for k in self.names()], dtype=np.float64)

    def replace(self, **kw) -> "Morphology":
        return dataclasses.replace(self, **kw)

    # Segment lengths in metres ------------------------------------------------------------
    def lengths(self) -> dict[str, float]:
        H = self.height
        return dict(
            head=self.head * H, torso=self.torso * H, thigh=self.thigh * H, shin=self.shin * H,
            heel=self.heel * H, shoulder_width=self.shoulder_width, upper_arm=self.upper_arm,
            lower_arm=self.lower_arm, hip_width=self.hip_width,
        )  # fmt: skip

    def leg_length(self) -> float:
        """Hip joint to sole, metres (what :func:`pdlib.body.motion.retarget` scales the root by)."""
        return (self.thigh + self.shin + self.heel) * self.height


def midpoint(a: Morphology, b: Morphology, t: float = 0.5) -> Morphology:
    """The character between ``a`` and ``b`` (``t=0.5``: the paper's "A+X" test characters)."""
    if not 0.0 <= t <= 1.0:
        raise ValueError(f"midpoint t must be in [0, 1], got {t}")
    return Morphology.from_array((1 - t) * a.to_array() + t * b.to_array())


A = Morphology()
# Nine caricatures in the spirit of paper Fig. 9 (the paper does not list its numbers).
PRESETS: dict[str, Morphology] = {
    "A": A,
    "B": Morphology(height=1.50, head=0.26, torso=0.27, thigh=0.22, shin=0.22, heel=0.03,
                    shoulder_width=0.34, upper_arm=0.24, lower_arm=0.22, hip_width=0.16),  # big head
    "C": Morphology(height=1.70, head=0.15, torso=0.38, thigh=0.22, shin=0.22, heel=0.03,
                    shoulder_width=0.40, upper_arm=0.28, lower_arm=0.26, hip_width=0.18),  # long torso
    "D": Morphology(height=1.95, head=0.13, torso=0.24, thigh=0.30, shin=0.30, heel=0.03,
                    shoulder_width=0.40, upper_arm=0.32, lower_arm=0.30, hip_width=0.18),  # long legs
    "E": Morphology(height=1.45, head=0.20, torso=0.36, thigh=0.20, shin=0.20, heel=0.04,
                    shoulder_width=0.38, upper_arm=0.24, lower_arm=0.22, hip_width=0.20),  # short legs
    "F": Morphology(height=1.75, head=0.16, torso=0.27, thigh=0.24, shin=0.24, heel=0.09,
                    shoulder_width=0.36, upper_arm=0.28, lower_arm=0.26, hip_width=0.16),  # tall heels
    "G": Morphology(height=1.80, head=0.16, torso=0.29, thigh=0.26, shin=0.26, heel=0.03,
                    shoulder_width=0.58, upper_arm=0.31, lower_arm=0.29, hip_width=0.15),  # wide shoulders
    "H": Morphology(height=1.65, head=0.17, torso=0.285, thigh=0.26, shin=0.255, heel=0.03,
                    shoulder_width=0.36, upper_arm=0.43, lower_arm=0.41, hip_width=0.17),  # long arms
    "I": Morphology(height=1.42, head=0.19, torso=0.30, thigh=0.24, shin=0.24, heel=0.03,
                    shoulder_width=0.28, upper_arm=0.22, lower_arm=0.20, hip_width=0.31),  # short, wide hips
    "J": Morphology(height=2.00, head=0.14, torso=0.28, thigh=0.27, shin=0.28, heel=0.03,
                    shoulder_width=0.30, upper_arm=0.36, lower_arm=0.34, hip_width=0.12),  # tall, lanky
}  # fmt: skip
PRESET_NOTES = {
    "A": "DeepMimic humanoid", "B": "big head", "C": "long torso", "D": "long legs",
    "E": "short legs", "F": "tall heels", "G": "wide shoulders", "H": "long arms",
    "I": "short, wide hips", "J": "tall and lanky",
}  # fmt: skip


def get_morphology(name_or_morph) -> Morphology:
    """A body from the kit's body syntax, or a Morphology as is:

    * a preset letter, ``"A"`` .. ``"J"``;
    * a weighted blend of presets, ``"A+D"`` (the paper's midpoint "A+X") or ``"A+3D"`` (one part
      A, three parts D: three quarters of the way from A to D); in general ``"wX+vY+..."`` with
      non-negative weights, normalised to sum to 1;
    * parameter values, ``"height=1.75,thigh=0.28"``: the others from A; the height fractions
      not given are rescaled so that the five sum to 1 (``ValueError`` if they cannot be).
    """
    if isinstance(name_or_morph, Morphology):
        return name_or_morph
    text = str(name_or_morph).strip()
    key = text.upper()
    if key in PRESETS:
        return PRESETS[key]
    if "=" in text:
        return _from_values(text)
    if "+" in key:
        weights: dict[str, float] = {}
        for term in key.split("+"):
            m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)?\s*\*?\s*([A-Z])\s*", term)
            if not m or m.group(2) not in PRESETS:
                raise ValueError(f"unknown morphology {name_or_morph!r}: term {term.strip()!r} is not a preset "
                                 f"letter {sorted(PRESETS)} with an optional weight (e.g. 'A+3D')")  # fmt: skip
            weights[m.group(2)] = weights.get(m.group(2), 0.0) + float(m.group(1) or 1.0)
        total = sum(weights.values())
        if not total > 0:
            raise ValueError(f"morphology {name_or_morph!r}: the weights must not all be zero")
        return Morphology.from_array(sum(w / total * PRESETS[k].to_array() for k, w in weights.items()))
    raise ValueError(f"unknown morphology {name_or_morph!r}: use a preset letter {sorted(PRESETS)}, a blend "
                     "such as 'A+D' or 'A+3D', or values such as 'height=1.75,thigh=0.28'")  # fmt: skip


def _from_values(text: str) -> Morphology:
    """``"height=1.75,thigh=0.28"`` -> a Morphology (see :func:`get_morphology`)."""
    given: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, eq, value = part.partition("=")
        name = name.strip()
        if not eq or name not in Morphology.names():
            raise ValueError(f"body {text!r}: {part!r} is not NAME=VALUE with NAME one of {', '.join(Morphology.names())}")
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"body {text!r}: {name}={value.strip()!r} is not a number") from None
        lo, hi = Morphology.ranges()[name]
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"body {text!r}: {name}={v:g} is out of range [{lo}, {hi}]")
        given[name] = v
    d = dataclasses.asdict(A)
    d.update(given)
    fixed = [k for k in FRACTIONS if k in given]
    free = [k for k in FRACTIONS if k not in given]
    rest = 1.0 - sum(given[k] for k in fixed)
    if free:
        if not rest > 0:
            raise ValueError(f"body {text!r}: the fractions given ({', '.join(fixed)}) sum to {1 - rest:.3f}, "
                             f"leaving nothing for {', '.join(free)}: they cannot be renormalised")  # fmt: skip
        scale = rest / sum(A_frac for A_frac in (getattr(A, k) for k in free))
        for k in free:
            d[k] = getattr(A, k) * scale
    try:
        return Morphology(**d)
    except ValueError as e:
        raise ValueError(f"body {text!r}: after renormalising the fractions, {e}") from None


####################################################################################################
# Geometry: segment frames and collision shapes for a morphology
####################################################################################################


@dataclass
class _Seg:
    """One body of the model: offset from the parent joint, collision geom, mass."""

    name: str
    parent: str | None
    pos: tuple[float, float, float]
    geom: dict  # MJCF attributes of the collision geom (type, size, pos/fromto)
    volume: float  # m^3
    mass: float = 0.0


def _capsule_volume(r: float, length: float) -> float:
    return math.pi * r * r * length + 4.0 / 3.0 * math.pi * r**3


def _sphere_volume(r: float) -> float:
    return 4.0 / 3.0 * math.pi * r**3


def _segments(morph: Morphology) -> list[_Seg]:
    """The 15 bodies of ``morph`` (with masses at A's densities), in BODY_NAMES order."""
    L = morph.lengths()
    sH = morph.height / H_A  # thickness scale
    k_torso = L["torso"] / (_REF["root_to_chest"] + _REF["chest_to_neck"])
    k_head = L["head"] / (_REF["neck_to_head_centre"] + _REF["head_radius"])
    segs: list[_Seg] = []

    def limb(name, parent, pos, key, k_len):
        _, r, a, b = _GEOM_A[key]
        r, a, b = r * sH, a * k_len, b * k_len
        # keep the capsule inside the segment even when thickness outgrows length
        a, b = max(a, 0.0), max(b, a + 1e-3)
        geom = dict(type="capsule", size=f"{r:.5f}", fromto=f"0 0 {-a:.5f} 0 0 {-b:.5f}")
        segs.append(_Seg(name, parent, pos, geom, _capsule_volume(r, b - a)))

    def ball(name, parent, pos, radius, centre):
        geom = dict(type="sphere", size=f"{radius:.5f}", pos=f"0 0 {centre:.5f}")
        segs.append(_Seg(name, parent, pos, geom, _sphere_volume(radius)))

    root_chest = L["torso"] * _REF["root_to_chest"] / (_REF["root_to_chest"] + _REF["chest_to_neck"])
    chest_neck = L["torso"] - root_chest
    ball("root", None, (0.0, 0.0, 0.0), _GEOM_A["root"][1] * sH, _GEOM_A["root"][2] * k_torso)
    ball("chest", "root", (0.0, 0.0, root_chest), _GEOM_A["chest"][1] * sH, _GEOM_A["chest"][2] * k_torso)
    ball("neck", "chest", (0.0, 0.0, chest_neck), _REF["head_radius"] * k_head, _REF["neck_to_head_centre"] * k_head)
    for side, sgn in (("right", -1.0), ("left", 1.0)):
        sh_pos = (_REF["shoulder_back"] * sH, sgn * L["shoulder_width"] / 2, _REF["shoulder_up"] * k_torso)
        limb(f"{side}_shoulder", "chest", sh_pos, "shoulder", L["upper_arm"] / _REF["upper_arm"])
        limb(f"{side}_elbow", f"{side}_shoulder", (0.0, 0.0, -L["upper_arm"]), "elbow", L["lower_arm"] / _REF["lower_arm"])
        ball(f"{side}_wrist", f"{side}_elbow", (0.0, 0.0, -L["lower_arm"]), _GEOM_A["wrist"][1] * sH, 0.0)
    for side, sgn in (("right", -1.0), ("left", 1.0)):
        limb(f"{side}_hip", "root", (0.0, sgn * L["hip_width"] / 2, 0.0), "hip", L["thigh"] / _REF["thigh"])
        limb(f"{side}_knee", f"{side}_hip", (0.0, 0.0, -L["thigh"]), "knee", L["shin"] / _REF["shin"])
        # foot: a box from the sole (heel below the ankle) to just above the ankle
        flen, fwid, fwd = (v * sH for v in _GEOM_A["foot"])
        top = _REF["foot_top"] * sH
        hz = (L["heel"] + top) / 2
        geom = dict(type="box", size=f"{flen / 2:.5f} {fwid / 2:.5f} {hz:.5f}", pos=f"{fwd:.5f} 0 {top - hz:.5f}")
        segs.append(_Seg(f"{side}_ankle", f"{side}_knee", (0.0, 0.0, -L["shin"]), geom, flen * fwid * 2 * hz))
    order = {n: i for i, n in enumerate(BODY_NAMES)}
    segs.sort(key=lambda s: order[s.name])
    return segs


_DENSITY: dict[str, float] = {s.name: _MASS[s.name] / s.volume for s in _segments(Morphology())}


def body_masses(morph: Morphology) -> dict[str, float]:
    """Mass of each body in kg: A's density for that body times the body's volume."""
    return {s.name: _DENSITY[s.name] * s.volume for s in _segments(morph)}


def total_mass(morph: Morphology) -> float:
    return float(sum(body_masses(morph).values()))


def standing_root_height(morph: Morphology) -> float:
    """Height of the root (hip joints) above flat ground in the zero pose, metres."""
    return morph.leg_length()


####################################################################################################
# PD gains
####################################################################################################


def _gain_key(joint: str) -> str:
    for k in _KP:
        if k in joint:
            return k
    raise KeyError(joint)


def pd_gains(morph: Morphology) -> dict[str, tuple[float, float, float]]:
    """``{joint: (kp Nm/rad, kd Nms/rad, torque limit Nm)}`` for the 28 hinges.

    DeepMimic's values times ``max(global, subtree)``: ``global = M/M_A * H/H_A`` (torque to
    hold the whole body scales with mass times length), ``subtree`` = the same ratio for the
    bodies the joint carries (so a big head gets a stronger neck).
    """
    masses, masses_a = body_masses(morph), body_masses(Morphology())
    g = (sum(masses.values()) / MASS_A) * (morph.height / H_A)
    L, La = morph.lengths(), Morphology().lengths()
    children = {
        "chest": (["chest", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
                   "left_elbow", "left_wrist"], L["torso"] + L["head"], La["torso"] + La["head"]),
        "neck": (["neck"], L["head"], La["head"]),
        "shoulder": (["right_shoulder", "right_elbow", "right_wrist"], L["upper_arm"] + L["lower_arm"],
                     La["upper_arm"] + La["lower_arm"]),
        "elbow": (["right_elbow", "right_wrist"], L["lower_arm"], La["lower_arm"]),
    }  # fmt: skip
    out = {}
    for j in JOINT_NAMES:
        key = _gain_key(j)
        f = g
        if key in children:
            bodies, l, la = children[key]
            bodies = [b.replace("right", "left") if "left" in j else b for b in bodies]
            f = max(f, sum(masses[b] for b in bodies) * l / (sum(masses_a[b] for b in bodies) * la))
        out[j] = (_KP[key] * f, _KD[key] * f, _TORQUE[key] * f)
    return out


####################################################################################################
# MJCF
####################################################################################################

TIMESTEP = 1.0 / 240.0  # s; see pdlib.sim.env for the choice (issue: fast simulation)


def _fmt(v) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def _character_xml(morph: Morphology, prefix: str = "", pos=(0.0, 0.0, None), rgba="0.8 0.6 0.45 1",
                   actuators: bool = True, collide: bool = True) -> tuple[str, str]:
    """(worldbody xml, actuator xml) of one character; names get ``prefix``."""
    segs = {s.name: s for s in _segments(morph)}
    masses = body_masses(morph)
    gains = pd_gains(morph)
    z0 = pos[2] if pos[2] is not None else standing_root_height(morph) + 0.002
    kids: dict[str | None, list[str]] = {}
    for name in BODY_NAMES:
        kids.setdefault(segs[name].parent, []).append(name)
    con = 'contype="1" conaffinity="0"' if collide else 'contype="0" conaffinity="0"'

    def body(name: str, depth: int) -> str:
        s = segs[name]
        ind = "  " * depth
        bpos = (pos[0], pos[1], z0) if s.parent is None else s.pos
        lines = [f'{ind}<body name="{prefix}{name}" pos="{_fmt(bpos)}">']
        if s.parent is None:
            lines.append(f'{ind}  <freejoint name="{prefix}root"/>')
            lines.append(f'{ind}  <camera name="{prefix}track" mode="trackcom" pos="2.1 -2.1 0.35" xyaxes="0.707 0.707 0 -0.07 0.07 0.995"/>')
        if name in BALL_ORDER:
            for a in BALL_ORDER[name]:
                lines.append(f'{ind}  <joint name="{prefix}{name}_{a}" axis="{_fmt(_AXES[a])}"/>')
        elif name in HINGE_RANGE:
            lo, hi = HINGE_RANGE[name]
            lines.append(f'{ind}  <joint name="{prefix}{name}" axis="0 -1 0" range="{lo} {hi}"/>')
        attrs = " ".join(f'{k}="{v}"' for k, v in s.geom.items())
        lines.append(f'{ind}  <geom name="{prefix}{name}" {attrs} mass="{masses[name]:.6g}" {con} rgba="{rgba}"/>')
        for k in kids.get(name, []):
            lines.append(body(k, depth + 1))
        lines.append(f"{ind}</body>")
        return "\n".join(lines)

    world = body("root", 2)
    act = ""
    if actuators:
        rows = []
        for j in JOINT_NAMES:
            kp, kd, tau = gains[j]
            rows.append(
                f'    <position name="{prefix}{j}" joint="{prefix}{j}" kp="{kp:.6g}" kv="{kd:.6g}" '
                f'forcerange="{-tau:.6g} {tau:.6g}" ctrlrange="-6.2832 6.2832"/>'
            )
        act = "\n".join(rows)
    return world, act


def _header(name: str, timestep: float) -> str:
    return f"""<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.8g}" integrator="implicitfast"/>
  <default>
    <joint damping="0.5" armature="0.01" limited="false"/>
    <geom condim="3" friction="1.0 0.01 0.001" solref="0.01 1"/>
  </default>
  <visual><global offwidth="1920" offheight="1080"/><quality shadowsize="2048"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.76" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.05"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.9 0.93 0.97" rgb2="0.6 0.7 0.8" width="256" height="256"/>
"""


def _ground(terrain: "Terrain | None") -> tuple[str, str]:
    """(asset xml, worldbody xml) for the ground: a plane, or the terrain's heightfield."""
    if terrain is None or terrain.is_flat:
        return "", '    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1"/>'
    return terrain.mjcf_asset(), terrain.mjcf_geom()


def build_mjcf(morph: Morphology | str = "A", terrain: "Terrain | None" = None, timestep: float = TIMESTEP) -> str:
    """MJCF text of one character on flat ground or on ``terrain``.

    The character stands at the origin, facing +x, feet on the ground at z = 0 (the terrain is
    shifted so that its height under the origin is 0). 15 bodies, a free root and 28 hinges
    (``JOINT_NAMES``), 28 PD position actuators (``ctrl`` = target angle, radians).
    """
    morph = get_morphology(morph)
    asset, ground = _ground(terrain)
    world, act = _character_xml(morph)
    return (
        _header("pdlib_humanoid", timestep) + asset + "  </asset>\n"
        "  <worldbody>\n"
        '    <light name="sun" directional="true" pos="0 0 5" dir="-0.3 0.3 -1" castshadow="false"/>\n'
        f"{ground}\n{world}\n  </worldbody>\n  <actuator>\n{act}\n  </actuator>\n</mujoco>\n"
    )


def build_scene(morphs: dict[str, Morphology] | list[Morphology], spacing: float = 0.9,
                terrain: "Terrain | None" = None, actuators: bool = False) -> str:
    """Several characters in one model, side by side along +y (names prefixed ``<key>_``).

    Used for figures (paper Fig. 9) and multi-character videos; each character is a full,
    independent body tree, so its qpos block is 7 + 28 numbers.
    """
    if not isinstance(morphs, dict):
        morphs = {f"c{i}": m for i, m in enumerate(morphs)}
    palette = ["0.85 0.6 0.45 1", "0.45 0.65 0.85 1", "0.55 0.8 0.5 1", "0.9 0.75 0.35 1", "0.75 0.5 0.8 1"]
    worlds, acts = [], []
    n = len(morphs)
    for i, (key, m) in enumerate(morphs.items()):
        y = (i - (n - 1) / 2) * spacing
        w, a = _character_xml(get_morphology(m), prefix=f"{key}_", pos=(0.0, -y, None),
                              rgba=palette[i % len(palette)], actuators=actuators)
        worlds.append(w)
        acts.append(a)
    asset, ground = _ground(terrain)
    return (
        _header("pdlib_scene", TIMESTEP) + asset + "  </asset>\n  <worldbody>\n"
        '    <light name="sun" directional="true" pos="0 0 5" dir="-0.3 0.3 -1" castshadow="false"/>\n'
        f"{ground}\n" + "\n".join(worlds) + "\n  </worldbody>\n"
        + (f"  <actuator>\n{chr(10).join(acts)}\n  </actuator>\n" if actuators else "")
        + "</mujoco>\n"
    )


def load_model(morph: Morphology | str = "A", terrain: "Terrain | None" = None, timestep: float = TIMESTEP):
    """Compile :func:`build_mjcf` into a ``mujoco.MjModel``."""
    import mujoco

    return mujoco.MjModel.from_xml_string(build_mjcf(morph, terrain, timestep))
