"""A corpus of generic GelSight contacts for pretraining the tactile encoder (FAF's role, issue 18 item 5).

FeelAnyForce pretrains its tactile encoder on many indenters pressed into a GelSight at known force,
never on the manipulation tasks. This module does the same with the project's renderer
(:mod:`.gelsight`): a corpus of single frames of *generic* contacts -- fifteen indenter families
(:data:`INDENTER_FAMILIES`: spheres, ellipsoids, cones, rods, wedge edges, rings, squares, rectangles,
triangles, polygons, stars, crosses, dot arrays, knurled gratings, irregular blobs), each with its own
random size and proportions -- at random normal force, shear, torsion, orientation, scale and position,
on random sensors (renderer seeds: illumination, markers, noise, force gain, left or right finger),
plus no-contact frames and temporal pairs of slip (the contact point jumps, the shear releases) and of
stick (the shear builds, the contact stays). It never renders a task episode and none of the five task
imprints (:data:`~.world.CONTACT_SHAPES`) is among the indenters.

The frames go through the chain the task frames go through, so their domain matches: the renderer at
the GelSight's 320x240 (no MJPG of its own), JPEG quality 90 into the bag, then the exporter's decode
(:func:`~skillformer_core.images.image_from_compressed` at the export size: a DCT-domain 1/4 decode
and an INTER_AREA resize to 64x48); a share of the frames (``raw_fraction``) takes the raw-topic chain
instead (the sensor's own MJPG artefacts, quality 90, then INTER_AREA). Each sensor's no-contact frame
(what FAF subtracts, the first frame of an episode online) goes through the same chain.

Labels are what the *image* shows: the contact as the rendering sensor sees it (a right finger sees it
mirrored, :meth:`ContactState.mirrored`). Units are those of :class:`~.world.ContactState` (reference
pixels of a 320x240 frame, radians, force in [0, ~1.3]).

The task renderer is untouched: :class:`CorpusRenderer` only overrides which height profile is pressed
into the gel (:meth:`GelSightRenderer._profile`); every task recording stays byte-identical.

Determinism: everything is a function of ``CorpusConfig.seed``; sensor ``s`` draws from
``SeedSequence([seed, s])`` and the indenter bank from its own stream, so a corpus with more sensors
holds the smaller one's frames as its first ones. Cost: ~3-4 ms per frame on one core (render, JPEG
encode, reduced decode).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np

from ..errors import ConfigError
from ..images import image_from_compressed, image_to_compressed, resize
from .gelsight import _PROFILE_RES, _REF_H, GelSightRenderer
from .world import TACTILE_REFERENCE_SIZE, ContactState

__all__ = [
    "INDENTER_FAMILIES",
    "CORPUS_VERSION",
    "CorpusConfig",
    "IndenterContact",
    "CorpusRenderer",
    "TactileCorpus",
    "indenter_profile",
    "export_chain",
    "generate_corpus",
]

#: Bump when a frame or label for the same config would change.
CORPUS_VERSION = 1

#: Generic indenter families (the shape classes of the corpus). None of them is a task object's imprint.
INDENTER_FAMILIES = (
    "sphere", "ellipsoid", "cone", "rod", "wedge", "ring", "square", "rectangle", "triangle", "polygon",
    "star", "cross", "dots", "grating", "blob",
)

# Sampling ranges of a contact (reference pixels / radians). Shear and torsion are drawn from a mixture:
# half of the draws small (the tasks' 0.5-2.5 px drags and 0.03-0.1 rad twists), half wide.
_FORCE = (0.05, 1.3)
_SHEAR_SMALL_STD, _SHEAR_WIDE = 1.5, 6.0
_TWIST_SMALL_STD, _TWIST_WIDE = 0.06, 0.25
_OFFSET = (60.0, 45.0)
_SCALE = (0.75, 1.3)
_SLIP_JUMP = (1.0, 8.0)


def _check_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"CorpusConfig.{name} must be an int >= {minimum}, got {value!r}")


def _check_fraction(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ConfigError(f"CorpusConfig.{name} must be a number in [0, 1], got {value!r}")


@dataclass(frozen=True)
class CorpusConfig:
    """What :func:`generate_corpus` renders. Every field is validated on construction."""

    #: Root seed of everything (sensors, indenters, contacts). Pretraining and probes use disjoint seeds.
    seed: int = 0
    #: Number of random sensors (renderer seeds, left or right finger at random).
    sensors: int = 64
    #: Frames per sensor (a slip/stick pair counts two).
    frames_per_sensor: int = 256
    #: (W, H) of the corpus frames: the export size the tactile encoder sees.
    size: tuple[int, int] = (64, 48)
    #: Share of frames without contact (the sensor at rest, fresh noise).
    no_contact_fraction: float = 0.12
    #: Share of contact frames that start a temporal pair (slip or stick, half each).
    pair_fraction: float = 0.2
    #: Share of sensors recorded as a raw topic (sensor MJPG, then resize) instead of JPEG in the bag.
    raw_fraction: float = 0.25
    #: JPEG quality of the bag (the paper-scale set's) and of the sensor's MJPG on raw topics.
    jpeg_quality: int = 90
    #: Random variants (sizes, proportions) per indenter family in the corpus's indenter bank.
    variants_per_family: int = 12
    #: Indenter families used (a subset of INDENTER_FAMILIES; their order fixes the class ids).
    families: tuple[str, ...] = INDENTER_FAMILIES

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"CorpusConfig.seed must be an int >= 0, got {self.seed!r}")
        _check_int("sensors", self.sensors, 1)
        _check_int("frames_per_sensor", self.frames_per_sensor, 2)
        size = self.size
        if (not isinstance(size, (tuple, list)) or len(size) != 2
                or any(isinstance(v, bool) or not isinstance(v, int) or not 16 <= v <= 320 for v in size)):
            raise ConfigError(f"CorpusConfig.size must be (W, H) with ints in [16, 320], got {size!r}")
        object.__setattr__(self, "size", (int(size[0]), int(size[1])))
        for name in ("no_contact_fraction", "pair_fraction", "raw_fraction"):
            _check_fraction(name, getattr(self, name))
        _check_int("jpeg_quality", self.jpeg_quality, 1)
        if self.jpeg_quality > 100:
            raise ConfigError(f"CorpusConfig.jpeg_quality must be in [1, 100], got {self.jpeg_quality}")
        _check_int("variants_per_family", self.variants_per_family, 1)
        families = tuple(self.families) if isinstance(self.families, (tuple, list)) else self.families
        if (not isinstance(families, tuple) or not families or len(set(families)) != len(families)
                or any(f not in INDENTER_FAMILIES for f in families)):
            raise ConfigError(f"CorpusConfig.families must be distinct names out of {INDENTER_FAMILIES}, "
                              f"got {self.families!r}")
        object.__setattr__(self, "families", families)

    @property
    def num_frames(self) -> int:
        return self.sensors * self.frames_per_sensor

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "CorpusConfig":
        if not isinstance(data, Mapping):
            raise ConfigError(f"CorpusConfig must be a mapping, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"CorpusConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


# ------------------------------------------------------------------------------------- indenters
def _canvas() -> tuple[np.ndarray, np.ndarray, float]:
    """Reference-pixel coordinates (x, y) of the profile canvas and canvas pixels per reference pixel."""
    per_ref = _PROFILE_RES / _REF_H
    centre = (_PROFILE_RES - 1) / 2.0
    yy, xx = np.mgrid[0:_PROFILE_RES, 0:_PROFILE_RES].astype(np.float32)
    return (xx - centre) / per_ref, (yy - centre) / per_ref, per_ref


def _fill(polygons: list[np.ndarray]) -> np.ndarray:
    """Anti-aliased fill of polygons given in reference pixels around the canvas centre, in [0, 1]."""
    per_ref = _PROFILE_RES / _REF_H
    centre = (_PROFILE_RES - 1) / 2.0
    sup = 2  # 2x supersampled for clean edges
    mask = np.zeros((_PROFILE_RES * sup, _PROFILE_RES * sup), np.uint8)
    pts = [np.round((p * per_ref + centre + 0.5) * sup * 16.0).astype(np.int32).reshape(-1, 1, 2) for p in polygons]
    cv2.fillPoly(mask, pts, 255, lineType=cv2.LINE_AA, shift=4)
    return cv2.resize(mask, (_PROFILE_RES, _PROFILE_RES), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0


def _regular(vertices: int, radius: float, phase: float) -> np.ndarray:
    a = phase + 2.0 * np.pi * np.arange(vertices) / vertices
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)


def _dome(x: np.ndarray, y: np.ndarray, a: float, b: float) -> np.ndarray:
    return np.sqrt(np.clip(1.0 - (x / a) ** 2 - (y / b) ** 2, 0.0, None))


def indenter_profile(family: str, rng: np.random.Generator) -> np.ndarray:
    """A random unit height profile ``(R, R)`` float32 in [0, 1] of ``family`` (same canvas as the task
    imprints: it spans the 240 px reference height; soft edges of 2-4 reference pixels)."""
    if family not in INDENTER_FAMILIES:
        raise ConfigError(f"unknown indenter family {family!r}; known: {INDENTER_FAMILIES}")
    x, y, per_ref = _canvas()
    u = rng.uniform
    if family == "sphere":
        r = u(16.0, 70.0)
        height = np.clip(_dome(x, y, r, r) * u(1.0, 1.8), 0.0, 1.0)
    elif family == "ellipsoid":
        a, b = u(25.0, 80.0), u(10.0, 40.0)
        height = np.clip(_dome(x, y, a, b) * u(1.0, 1.6), 0.0, 1.0)
    elif family == "cone":
        r = u(18.0, 60.0)
        height = np.clip(1.0 - np.sqrt(x**2 + y**2) / r, 0.0, None) ** u(0.7, 1.3)
    elif family == "rod":  # a cylinder lying across the pad (a pen, a cable, a rod)
        w, half_len = u(4.0, 22.0), u(40.0, 160.0)
        height = np.sqrt(np.clip(1.0 - (y / w) ** 2, 0.0, None)) * (np.abs(x) <= half_len)
    elif family == "wedge":  # the edge of a flat object, pressed tilted: a ramp up to a sharp edge
        depth, half_len = u(12.0, 50.0), u(40.0, 160.0)
        height = np.clip((y + depth) / depth, 0.0, 1.0) * (y <= 0.0) * (np.abs(x) <= half_len)
    elif family == "ring":
        radius, width = u(14.0, 60.0), u(3.0, 10.0)
        d = np.sqrt(x**2 + y**2) - radius
        height = np.sqrt(np.clip(1.0 - (d / width) ** 2, 0.0, None))
    elif family == "square":
        height = _fill([_regular(4, u(15.0, 75.0), math.pi / 4.0)])
    elif family == "rectangle":
        hw, hl = u(8.0, 30.0), u(30.0, 90.0)
        height = _fill([np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])])
    elif family == "triangle":
        height = _fill([_regular(3, u(18.0, 70.0), -math.pi / 2.0)])
    elif family == "polygon":
        height = _fill([_regular(int(rng.integers(5, 9)), u(18.0, 70.0), u(0.0, math.pi))])
    elif family == "star":
        points, outer = int(rng.integers(4, 7)), u(25.0, 75.0)
        inner = outer * u(0.35, 0.6)
        radii = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
        a = np.arange(2 * points) * math.pi / points
        height = _fill([np.stack([radii * np.cos(a), radii * np.sin(a)], axis=1)])
    elif family == "cross":
        hl, hw = u(25.0, 75.0), u(5.0, 16.0)
        height = _fill([np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]]),
                        np.array([[-hw, -hl], [hw, -hl], [hw, hl], [-hw, hl]])])
    elif family == "dots":  # an array of bumps (a dimpled or studded surface)
        pitch, radius, extent = u(10.0, 24.0), 0.0, u(30.0, 80.0)
        radius = pitch * u(0.2, 0.4)
        gx = np.mod(x + pitch / 2.0, pitch) - pitch / 2.0
        gy = np.mod(y + pitch / 2.0, pitch) - pitch / 2.0
        if rng.random() < 0.5:  # staggered rows
            gx = np.mod(x + pitch / 2.0 + pitch / 2.0 * (np.floor((y + pitch / 2.0) / pitch) % 2), pitch) - pitch / 2.0
        height = _dome(gx, gy, radius, radius) * (x**2 + y**2 <= extent**2)
    elif family == "grating":  # a knurled or ribbed surface: parallel ridges over a patch
        pitch, half_len, half_wid = u(5.0, 14.0), u(30.0, 100.0), u(15.0, 50.0)
        ridges = 0.5 + 0.5 * np.cos(2.0 * np.pi * x / pitch)
        floor = u(0.0, 0.6)
        height = (floor + (1.0 - floor) * ridges) * (np.abs(x) <= half_len) * (np.abs(y) <= half_wid)
    else:  # "blob": an irregular smooth object (a random low-frequency field, thresholded)
        coarse = rng.normal(0.0, 1.0, size=(5, 5)).astype(np.float32)
        field_ = cv2.resize(coarse, (_PROFILE_RES, _PROFILE_RES), interpolation=cv2.INTER_CUBIC)
        radius = u(30.0, 70.0)
        envelope = np.clip(1.0 - (x**2 + y**2) / radius**2, 0.0, None)
        height = np.clip(envelope * (1.0 + 0.5 * field_) - 0.2, 0.0, None)
    height = height.astype(np.float32)
    if family in ("square", "rectangle", "triangle", "polygon", "star", "cross"):
        # Flat faces: the gel bulges a little less at the centre of a large face than at its rim.
        height *= 1.0 - u(0.0, 0.15) * np.clip((x**2 + y**2) / 70.0**2, 0.0, 1.0)
    height = cv2.GaussianBlur(height, (0, 0), u(2.0, 4.0) * per_ref)
    peak = float(height.max())
    if peak <= 1e-6:  # cannot happen for the ranges above; a flat profile would be a no-contact frame
        raise ConfigError(f"indenter {family!r} came out empty")
    profile = np.ascontiguousarray(height / peak, dtype=np.float32)
    profile.flags.writeable = False
    return profile


@dataclass(frozen=True, eq=False)
class IndenterContact(ContactState):
    """A :class:`ContactState` of a generic indenter: ``shape`` is an :data:`INDENTER_FAMILIES` name and
    ``profile`` its unit height profile (:func:`indenter_profile`). Rendered by :class:`CorpusRenderer`."""

    profile: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.shape not in INDENTER_FAMILIES:
            raise ConfigError(f"IndenterContact.shape must be one of {INDENTER_FAMILIES}, got {self.shape!r}")
        p = self.profile
        if not (isinstance(p, np.ndarray) and p.shape == (_PROFILE_RES, _PROFILE_RES) and p.dtype == np.float32):
            raise ConfigError(f"IndenterContact.profile must be float32 ({_PROFILE_RES}, {_PROFILE_RES})")
        # The remaining fields are checked by ContactState's own rules.
        ContactState(None, self.force, self.shear_px, self.twist_rad, self.angle_rad, self.scale, self.offset_px)


class CorpusRenderer(GelSightRenderer):
    """A :class:`GelSightRenderer` that also presses generic indenters (:class:`IndenterContact`)."""

    def _profile(self, contact: ContactState) -> np.ndarray:
        if isinstance(contact, IndenterContact):
            assert contact.profile is not None
            return contact.profile
        return super()._profile(contact)

    def oriented(self, contact: ContactState) -> ContactState:
        """The contact as this sensor's image shows it (mirrored on a right finger): the frame's label."""
        return self._oriented(contact)


def export_chain(frame: np.ndarray, size: tuple[int, int], compressed: bool, quality: int = 90) -> np.ndarray:
    """A rendered sensor frame as the exporter hands it to training: JPEG in the bag, decoded at ``size``
    (``compressed``), or a raw topic resized with INTER_AREA (the frame then carries the sensor's MJPG)."""
    if compressed:
        return image_from_compressed(image_to_compressed(frame, "jpeg", quality), "jpeg", size=size)
    return resize(frame, size)


# ----------------------------------------------------------------------------------------- corpus
@dataclass
class TactileCorpus:
    """Frames and labels; every per-frame array has the frame count N as its first axis.

    ``frames (N, H, W, 3)`` uint8 RGB at the export size; ``backgrounds (S, H, W, 3)`` the no-contact frame
    of each sensor (what FAF subtracts); ``sensor (N,)`` which one took each frame; ``side (S,)`` 0 = left,
    1 = right finger. Labels (as the image shows the contact): ``contact (N,)`` bool, ``family (N,)`` index
    into ``families`` (-1: no contact), ``force (N,)``, ``shear (N, 2)`` px, ``twist (N,)`` rad,
    ``offset (N, 2)`` px, ``scale (N,)``, ``angle (N,)`` rad (zero where there is no contact). Pairs:
    ``pair_first`` / ``pair_second (P,)`` frame indices (same sensor, same indenter, consecutive sensor
    frames), ``pair_slip (P,)`` bool (the contact point jumped: slip; else stick), ``pair_offset_delta
    (P, 2)`` px and ``pair_shear_delta (P, 2)`` px, second minus first.
    """

    config: CorpusConfig
    frames: np.ndarray
    backgrounds: np.ndarray
    sensor: np.ndarray
    side: np.ndarray
    contact: np.ndarray
    family: np.ndarray
    force: np.ndarray
    shear: np.ndarray
    twist: np.ndarray
    offset: np.ndarray
    scale: np.ndarray
    angle: np.ndarray
    pair_first: np.ndarray
    pair_second: np.ndarray
    pair_slip: np.ndarray
    pair_offset_delta: np.ndarray
    pair_shear_delta: np.ndarray

    _ARRAYS = ("frames", "backgrounds", "sensor", "side", "contact", "family", "force", "shear", "twist", "offset",
               "scale", "angle", "pair_first", "pair_second", "pair_slip", "pair_offset_delta", "pair_shear_delta")

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def families(self) -> tuple[str, ...]:
        return self.config.families

    def frame_backgrounds(self, index: np.ndarray | slice | None = None) -> np.ndarray:
        """The no-contact frame of each frame's sensor, ``(n, H, W, 3)``."""
        sensors = self.sensor if index is None else self.sensor[index]
        return self.backgrounds[sensors]

    def save(self, path: str | Path) -> Path:
        """One uncompressed ``.npz`` (config and version inside); written to a temporary name, then renamed."""
        import json

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp.npz")
        meta = json.dumps({"version": CORPUS_VERSION, "config": self.config.to_dict()})
        np.savez(tmp, meta=np.array(meta), **{name: getattr(self, name) for name in self._ARRAYS})
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path, expected: CorpusConfig | None = None) -> "TactileCorpus":
        """A saved corpus; ConfigError if it is of another version or (``expected``) another config."""
        import json

        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("version") != CORPUS_VERSION:
                raise ConfigError(f"{path}: tactile corpus version {meta.get('version')}, this code writes "
                                  f"{CORPUS_VERSION}: regenerate it")
            config = CorpusConfig.from_dict(meta["config"])
            if expected is not None and config != expected:
                raise ConfigError(f"{path}: corpus generated with {config}, expected {expected}")
            return cls(config=config, **{name: data[name] for name in cls._ARRAYS})


def _signed_mixture(rng: np.random.Generator, small_std: float, wide: float, n: int) -> np.ndarray:
    small = rng.normal(0.0, small_std, n)
    broad = rng.uniform(-wide, wide, n)
    return np.where(rng.random(n) < 0.5, small, broad)


def generate_corpus(config: CorpusConfig) -> TactileCorpus:
    """Render the corpus ``config`` describes (deterministic; ~3-4 ms per frame on one core)."""
    width, height = config.size
    families = config.families
    bank_rng = np.random.default_rng(np.random.SeedSequence([config.seed, 1_000_003]))
    bank = [[indenter_profile(f, bank_rng) for _ in range(config.variants_per_family)] for f in families]

    n, per = config.num_frames, config.frames_per_sensor
    frames = np.zeros((n, height, width, 3), np.uint8)
    backgrounds = np.zeros((config.sensors, height, width, 3), np.uint8)
    sensor = np.repeat(np.arange(config.sensors, dtype=np.int64), per)
    side = np.zeros(config.sensors, np.int64)
    contact = np.zeros(n, bool)
    family = np.full(n, -1, np.int64)
    force, twist, scale, angle = (np.zeros(n, np.float32) for _ in range(4))
    shear, offset = np.zeros((n, 2), np.float32), np.zeros((n, 2), np.float32)
    pairs: list[tuple[int, int, bool]] = []

    for s in range(config.sensors):
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, s]))
        side[s] = int(rng.random() < 0.5)
        compressed = bool(rng.random() >= config.raw_fraction)
        renderer = CorpusRenderer(TACTILE_REFERENCE_SIZE, ("left", "right")[side[s]],
                                  np.random.default_rng(rng.integers(0, 2**63)),
                                  None if compressed else config.jpeg_quality)
        frame_ids = rng.permutation(1009)[: per + 1]  # distinct noise / jitter slots, the first for the background
        chain = lambda image: export_chain(image, config.size, compressed, config.jpeg_quality)  # noqa: E731
        backgrounds[s] = chain(renderer.render(ContactState(), int(frame_ids[0])))
        k = 0
        while k < per:
            i = s * per + k
            if rng.random() < config.no_contact_fraction:
                frames[i] = chain(renderer.render(ContactState(), int(frame_ids[k + 1])))
                k += 1
                continue
            f = int(rng.integers(len(families)))
            state = IndenterContact(
                shape=families[f], profile=bank[f][int(rng.integers(config.variants_per_family))],
                force=float(rng.uniform(*_FORCE)),
                shear_px=tuple(float(v) for v in _signed_mixture(rng, _SHEAR_SMALL_STD, _SHEAR_WIDE, 2)),
                twist_rad=float(_signed_mixture(rng, _TWIST_SMALL_STD, _TWIST_WIDE, 1)[0]),
                angle_rad=float(rng.uniform(-math.pi, math.pi)), scale=float(rng.uniform(*_SCALE)),
                offset_px=(float(rng.uniform(-_OFFSET[0], _OFFSET[0])), float(rng.uniform(-_OFFSET[1], _OFFSET[1]))),
            )
            states = [state]
            pair = k + 1 < per and rng.random() < config.pair_fraction
            slip = bool(rng.random() < 0.5)
            if pair:
                direction = rng.normal(size=2)
                direction /= max(float(np.linalg.norm(direction)), 1e-9)
                shear_now = np.asarray(state.shear_px)
                if slip:  # the contact point jumps; the gel releases most of its shear (as in bottle capping)
                    jump = float(rng.uniform(*_SLIP_JUMP))
                    new_shear = 0.2 * shear_now + 0.2 * jump * direction
                    new_offset = np.asarray(state.offset_px) + jump * direction
                else:  # stick: the shear builds up, the contact stays where it is
                    new_shear = shear_now + rng.uniform(1.0, 4.0) * direction
                    new_offset = np.asarray(state.offset_px)
                states.append(dataclasses.replace(
                    state, shear_px=(float(new_shear[0]), float(new_shear[1])),
                    offset_px=(float(new_offset[0]), float(new_offset[1])),
                    force=float(np.clip(state.force * rng.uniform(0.9, 1.1), *_FORCE))))
            for j, st in enumerate(states):
                label = renderer.oriented(st)
                frames[i + j] = chain(renderer.render(st, int(frame_ids[k + j + 1])))
                contact[i + j], family[i + j] = True, f
                force[i + j], twist[i + j] = label.force, label.twist_rad
                scale[i + j], angle[i + j] = label.scale, label.angle_rad
                shear[i + j], offset[i + j] = label.shear_px, label.offset_px
            if pair:
                pairs.append((i, i + 1, slip))
            k += len(states)

    first = np.array([p[0] for p in pairs], np.int64)
    second = np.array([p[1] for p in pairs], np.int64)
    return TactileCorpus(
        config=config, frames=frames, backgrounds=backgrounds, sensor=sensor, side=side, contact=contact,
        family=family, force=force, shear=shear, twist=twist, offset=offset, scale=scale, angle=angle,
        pair_first=first, pair_second=second, pair_slip=np.array([p[2] for p in pairs], bool),
        pair_offset_delta=(offset[second] - offset[first]).astype(np.float32),
        pair_shear_delta=(shear[second] - shear[first]).astype(np.float32),
    )
