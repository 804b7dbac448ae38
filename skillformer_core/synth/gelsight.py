"""GelSight Mini-like tactile frames from a :class:`~.world.ContactState`.

What a real Mini with markers looks like, and what this renderer reproduces (NOTES.md "Sensors"):

* a smooth blue-green-to-magenta illumination gradient from the LED ring, darker vignetted borders,
  small gel non-uniformities and a few dust specks (all fixed per sensor: the *background layer*);
* a regular grid of dark marker dots printed on the gel, which move with the gel surface: under shear
  they translate, under torsion they rotate about the contact, under pressure they spread outward;
* contact as a soft, brighter and colour-shifted imprint of the object's shape whose slopes light up in
  the LED colours (the shading of a height map), growing in area and contrast with the normal force;
* per-frame sensor noise and the block artefacts of the MJPG stream the sensor delivers over USB.

Each shape of :data:`~.world.CONTACT_SHAPES` has a unit height profile precomputed once per process;
a frame is one affine warp of that profile, two Sobel filters and a handful of vectorised array
operations, so a 320x240 frame costs a few milliseconds. The right finger faces the left one: it sees
the contact mirrored (:meth:`ContactState.mirrored`) under its own, mirrored illumination.

Every per-frame random choice (noise pattern, small force jitter) is a function of the frame index and
the sensor's seed, so any frame can be regenerated on its own.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from ..errors import ConfigError
from .world import CONTACT_SHAPES, TACTILE_REFERENCE_SIZE, ContactState

__all__ = ["GelSightRenderer", "imprint_profile", "SIDES"]

SIDES = ("left", "right")

_REF_W, _REF_H = TACTILE_REFERENCE_SIZE
#: Side length (pixels) of the canvas of a unit imprint profile; it spans _REF_H reference pixels.
_PROFILE_RES = 192
#: Nominal imprint area (reference pixels^2) of the blind-search objects: equal for the three shapes, so
#: that their imprints differ in *shape* and not in size.
_SEARCH_AREA_PX2 = 96.0**2
#: Marker grid pitch as a fraction of the frame height (a Mini's 7 rows of dots).
_MARKER_PITCH = 1.0 / 7.0
_NOISE_BANK = 8
_JITTER_LEN = 1009  # prime, so the jitter and noise sequences do not share a period
#: Converts an indentation slope (depth per reference pixel) to an LED-colour contribution.
_SLOPE_GAIN = 7.0


def _smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _polygon(vertices: int, radius: float, phase: float = 0.0) -> np.ndarray:
    angles = phase + 2.0 * np.pi * np.arange(vertices) / vertices
    return np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)  # (V, 2)


@functools.lru_cache(maxsize=None)
def imprint_profile(shape: str) -> np.ndarray:
    """Unit height profile ``(R, R)`` float32 in [0, 1] of ``shape`` at full force.

    The canvas spans the reference frame height (240 px) centred on the contact; the profile's soft edges
    (a Gaussian of ~3 reference pixels) are the gel's elastic spread around a rigid edge.
    """
    if shape not in CONTACT_SHAPES:
        raise ConfigError(f"unknown contact shape {shape!r}; known: {CONTACT_SHAPES}")
    res = _PROFILE_RES
    per_ref = res / _REF_H  # canvas pixels per reference pixel
    centre = (res - 1) / 2.0
    yy, xx = np.mgrid[0:res, 0:res].astype(np.float32)
    x = (xx - centre) / per_ref  # reference pixels, (R, R)
    y = (yy - centre) / per_ref
    if shape == "bulb":
        # A glass sphere pressed into the gel: an elliptical dome (the bulb is longer than it is wide).
        a, b = 66.0, 50.0
        height = np.sqrt(np.clip(1.0 - (x / a) ** 2 - (y / b) ** 2, 0.0, None))
        height = np.clip(height * 1.6, 0.0, 1.0)  # flattened top: the gel conforms to the glass
    elif shape == "cap":
        # The knurled side of a bottle cap: a band across the pad with regular ridges.
        half_len, half_wid, pitch = 78.0, 30.0, 9.0
        band = (np.abs(x) <= half_len) & (np.abs(y) <= half_wid)
        across = np.sqrt(np.clip(1.0 - (y / (half_wid * 1.15)) ** 2, 0.0, None))
        ridges = 0.62 + 0.38 * (0.5 + 0.5 * np.cos(2.0 * np.pi * x / pitch))
        height = band * across * ridges
    else:
        # Flat end faces of the hidden objects, all of the same area (see _SEARCH_AREA_PX2).
        mask = np.zeros((res * 4, res * 4), np.uint8)  # 4x supersampled for clean edges
        if shape == "cube":
            side = math.sqrt(_SEARCH_AREA_PX2)
            verts = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64) * side / 2.0
        elif shape == "cylinder":
            verts = _polygon(96, math.sqrt(_SEARCH_AREA_PX2 / math.pi))
        else:  # pentagonal_prism: area of a regular pentagon = 2.37764 R^2
            verts = _polygon(5, math.sqrt(_SEARCH_AREA_PX2 / 2.37764), phase=-np.pi / 2.0)
        pts = np.round((verts * per_ref + centre + 0.5) * 4.0 * 16.0).astype(np.int32)  # 4 fractional bits
        cv2.fillPoly(mask, [pts.reshape(-1, 1, 2)], 255, lineType=cv2.LINE_AA, shift=4)
        height = cv2.resize(mask, (res, res), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        # A slight dome: the gel bulges less at the centre of a large flat face than at its rim.
        height *= 1.0 - 0.12 * np.clip((x**2 + y**2) / (0.5 * _SEARCH_AREA_PX2), 0.0, 1.0)
    sigma = 3.0 * per_ref
    height = cv2.GaussianBlur(height.astype(np.float32), (0, 0), sigma)
    profile = np.ascontiguousarray(height / max(float(height.max()), 1e-6), dtype=np.float32)
    profile.flags.writeable = False  # cached and shared by every renderer
    return profile


class GelSightRenderer:
    """Renders one GelSight Mini's frames; appearance parameters are drawn once from ``rng``.

    ``size`` is (W, H). ``jpeg_quality`` sets the MJPG artefacts baked into the frame (``None``: none,
    e.g. when the frame is JPEG-compressed into the bag anyway).
    """

    def __init__(
        self,
        size: tuple[int, int] = TACTILE_REFERENCE_SIZE,
        side: str = "left",
        rng: np.random.Generator | None = None,
        jpeg_quality: int | None = 88,
    ) -> None:
        width, height = size
        if width < 16 or height < 12:
            raise ConfigError(f"GelSightRenderer size must be at least 16x12, got {width}x{height}")
        if side not in SIDES:
            raise ConfigError(f"GelSightRenderer side must be one of {SIDES}, got {side!r}")
        if jpeg_quality is not None and not 1 <= jpeg_quality <= 100:
            raise ConfigError(f"GelSightRenderer jpeg_quality must be in [1, 100] or None, got {jpeg_quality}")
        rng = rng if rng is not None else np.random.default_rng(0)
        self.size = (int(width), int(height))
        self.side = side
        self.jpeg_quality = jpeg_quality
        self._k = height / _REF_H  # frame pixels per reference pixel
        # The two fingers are not identical: different LED brightness, gel and mounting pressure.
        self.force_gain = float(rng.uniform(0.93, 1.07))
        self._background = self._make_background(rng)  # (H, W, 3) float32, RGB
        self._markers_rest = self._make_marker_grid(rng)  # (N, 2) float64, frame px
        self._marker_radius = float(rng.uniform(0.0125, 0.0145) * width)
        self._marker_dark = float(rng.uniform(0.62, 0.74))
        self._light_x = np.array([rng.uniform(95, 125), rng.uniform(-30, -15), rng.uniform(-70, -45)], np.float32)
        self._light_y = np.array([rng.uniform(-35, -20), rng.uniform(70, 95), rng.uniform(-20, 5)], np.float32)
        self._contact_tint = np.array([rng.uniform(8, 16), rng.uniform(10, 20), rng.uniform(16, 28)], np.float32)
        if side == "right":
            self._light_x[0], self._light_x[2] = self._light_x[2], self._light_x[0]  # LEDs mirrored
        noise_std = float(rng.uniform(1.6, 3.0))
        noise = rng.normal(0.0, noise_std, size=(_NOISE_BANK, height, width, 3)).astype(np.float32)
        # Signed noise as two saturating uint8 layers: frame + positive part - negative part.
        self._noise_pos = np.clip(noise, 0, 255).astype(np.uint8)
        self._noise_neg = np.clip(-noise, 0, 255).astype(np.uint8)
        self._noise_order = rng.integers(0, _NOISE_BANK, size=_JITTER_LEN)
        self._force_jitter = rng.normal(0.0, 0.012, size=_JITTER_LEN).astype(np.float64)
        # Colour contribution per unit of (depth, x slope, y slope), one row per output channel.
        self._shading = np.stack([self._contact_tint, self._light_x * _SLOPE_GAIN, self._light_y * _SLOPE_GAIN], axis=1)
        self._background_u8 = np.clip(self._background + 0.5, 0, 255).astype(np.uint8)
        self._rest_frame = self._apply_markers(self._background_u8, self._markers_rest,
                                               np.zeros(len(self._markers_rest)))

    # -- static layers ----------------------------------------------------------------------------
    def _make_background(self, rng: np.random.Generator) -> np.ndarray:
        width, height = self.size
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        u = (xx - (width - 1) / 2.0) / (width / 2.0)  # [-1, 1] across
        v = (yy - (height - 1) / 2.0) / (width / 2.0)  # [-0.75, 0.75] for 4:3
        theta = rng.uniform(-0.4, 0.4) + (math.pi if self.side == "right" else 0.0)
        along = 0.5 + 0.5 * (u * math.cos(theta) + v * math.sin(theta)) / 1.15
        mix = _smoothstep(0.0, 1.0, along)[..., None]
        blue_green = np.array([rng.uniform(20, 45), rng.uniform(150, 180), rng.uniform(150, 185)], np.float32)
        magenta = np.array([rng.uniform(175, 205), rng.uniform(60, 90), rng.uniform(160, 195)], np.float32)
        colour = blue_green * (1.0 - mix) + magenta * mix  # (H, W, 3)
        # LED hot spot near the centre, darker vignetted rim (the gel's edge and the housing shadow).
        radial = u**2 + (v / 0.9) ** 2
        box = np.maximum(np.abs(u), np.abs(v) / 0.75)
        shade = (1.06 - 0.16 * radial) * (1.0 - 0.6 * _smoothstep(0.62, 1.08, box))
        shade *= float(rng.uniform(0.92, 1.06))
        colour *= shade[..., None]
        # Gel thickness / coating non-uniformity: a faint low-frequency mottle.
        mottle = cv2.resize(rng.normal(0.0, 1.0, size=(5, 7)).astype(np.float32), (width, height),
                            interpolation=cv2.INTER_CUBIC)
        colour += (3.5 * mottle)[..., None]
        # Dust specks on the gel: small, fixed, mostly dark.
        for _ in range(int(rng.integers(3, 8))):
            cx, cy = rng.uniform(0.1, 0.9) * width, rng.uniform(0.1, 0.9) * height
            radius = max(0.6, rng.uniform(0.5, 1.6) * self._k)
            amount = rng.uniform(0.25, 0.5) * (1.0 if rng.random() < 0.8 else -0.6)  # < 0: a bright fleck
            speck = np.zeros((height, width), np.float32)
            cv2.circle(speck, (int(cx * 16), int(cy * 16)), int(radius * 16), 1.0, -1, cv2.LINE_AA, 4)
            colour *= (1.0 - amount * cv2.GaussianBlur(speck, (0, 0), 0.6))[..., None]
        return np.ascontiguousarray(np.clip(colour, 0.0, 255.0), dtype=np.float32)

    def _make_marker_grid(self, rng: np.random.Generator) -> np.ndarray:
        width, height = self.size
        pitch = _MARKER_PITCH * height * rng.uniform(0.97, 1.03)
        cols, rows = int(width / pitch), int(height / pitch)
        gx = (np.arange(cols) - (cols - 1) / 2.0) * pitch
        gy = (np.arange(rows) - (rows - 1) / 2.0) * pitch
        grid = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)  # (rows*cols, 2), centred
        angle = rng.uniform(-0.025, 0.025)  # the printed grid is never perfectly square to the sensor
        rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        grid = grid @ rot.T + np.array([width / 2.0, height / 2.0]) + rng.uniform(-0.2, 0.2, 2) * pitch
        grid += rng.normal(0.0, 0.35 * self._k, size=grid.shape)  # printing tolerance
        return grid

    # -- per frame ----------------------------------------------------------------------------------
    def background(self) -> np.ndarray:
        """The no-contact frame (markers at rest, no noise), uint8 RGB ``(H, W, 3)``."""
        return self._rest_frame.copy()

    @property
    def marker_rest_px(self) -> np.ndarray:
        """Rest positions ``(N, 2)`` (x, y) of the marker dots, frame pixels."""
        return self._markers_rest.copy()

    def _oriented(self, contact: ContactState) -> ContactState:
        return contact.mirrored() if self.side == "right" else contact

    def _profile(self, contact: ContactState) -> np.ndarray:
        """The unit height profile ``(R, R)`` of what ``contact`` presses into the gel (a task object's
        :func:`imprint_profile`; the generic indenters of :mod:`.tactile_corpus` override this)."""
        return imprint_profile(contact.shape)  # type: ignore[arg-type]

    def _imprint(self, contact: ContactState, force: float) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
        """The contact's unit profile warped into the frame, cropped to its support.

        Returns the profile crop ``(h, w)`` float32, the crop's top-left (x0, y0) in the frame and the
        contact centre (x, y) in frame pixels. Only this region needs shading.
        """
        width, height = self.size
        profile = self._profile(contact)
        grow = 0.6 + 0.4 * math.sqrt(min(force, 1.3))  # the contact patch spreads with load
        scale = grow * contact.scale * self._k * _REF_H / _PROFILE_RES  # frame px per canvas px
        cos, sin = math.cos(contact.angle_rad) * scale, math.sin(contact.angle_rad) * scale
        centre = np.array([width / 2.0 + contact.offset_px[0] * self._k,
                           height / 2.0 + contact.offset_px[1] * self._k])
        c = (_PROFILE_RES - 1) / 2.0
        matrix = np.array([[cos, -sin, centre[0] - cos * c + sin * c],
                           [sin, cos, centre[1] - sin * c - cos * c]], np.float64)
        corners = np.array([[0, 0, 1], [_PROFILE_RES, 0, 1], [_PROFILE_RES, _PROFILE_RES, 1], [0, _PROFILE_RES, 1]],
                           np.float64) @ matrix.T  # (4, 2)
        x0, y0 = (max(int(v), 0) for v in np.floor(corners.min(axis=0)) - 2)
        x1, y1 = min(int(np.ceil(corners[:, 0].max())) + 2, width), min(int(np.ceil(corners[:, 1].max())) + 2, height)
        if x1 <= x0 or y1 <= y0:
            return np.zeros((0, 0), np.float32), (0, 0), centre
        matrix[:, 2] -= (x0, y0)
        crop = cv2.warpAffine(profile, matrix, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        return crop, (x0, y0), centre

    def _displacements(self, contact: ContactState, weight: np.ndarray, centre: np.ndarray, force: float) -> np.ndarray:
        """Marker displacement ``(N, 2)`` in frame pixels for contact weights ``(N,)`` in [0, 1]."""
        rel = self._markers_rest - centre  # (N, 2)
        # The whole gel is dragged a little by a contact; the contact region follows the object.
        follow = (0.18 + 0.82 * weight)[:, None]
        shear = np.asarray(contact.shear_px, np.float64) * self._k * follow
        angle = contact.twist_rad * weight
        cos, sin = np.cos(angle) - 1.0, np.sin(angle)
        twist = np.stack([cos * rel[:, 0] - sin * rel[:, 1], sin * rel[:, 0] + cos * rel[:, 1]], axis=1)
        spread = 0.05 * min(force, 1.3) * weight[:, None] * rel  # pressure pushes gel outward
        return shear + twist + spread

    def _weights(self, crop: np.ndarray, origin: tuple[int, int]) -> np.ndarray:
        """Contact weight in [0, 1] under each rest marker (0 outside the imprint crop)."""
        weight = np.zeros(len(self._markers_rest), np.float64)
        if crop.size == 0:
            return weight
        h, w = crop.shape
        xs = np.rint(self._markers_rest[:, 0]).astype(np.int64) - origin[0]
        ys = np.rint(self._markers_rest[:, 1]).astype(np.int64) - origin[1]
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        weight[inside] = np.clip(crop[ys[inside], xs[inside]] * 1.25, 0.0, 1.0)
        return weight

    def marker_positions(self, contact: ContactState) -> np.ndarray:
        """Marker positions ``(N, 2)`` (x, y, frame pixels) under ``contact`` (the ground truth of shear)."""
        contact = self._oriented(contact)
        if not contact.in_contact:
            return self._markers_rest.copy()
        force = contact.force * self.force_gain
        crop, origin, centre = self._imprint(contact, force)
        return self._markers_rest + self._displacements(contact, self._weights(crop, origin), centre, force)

    def _apply_markers(self, image: np.ndarray, positions: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """``image`` (uint8) with the dark marker dots drawn at ``positions``."""
        width, height = self.size
        mask = np.zeros((height, width), np.uint8)
        centres = np.rint(positions * 16.0).astype(np.int64).tolist()  # 4 fractional bits for cv2
        radii = np.maximum(np.rint(self._marker_radius * (1.0 + 0.15 * weight) * 16.0), 8).astype(np.int64).tolist()
        for (x, y), radius in zip(centres, radii):  # dots flatten and widen where pressed
            cv2.circle(mask, (x, y), radius, 255, -1, cv2.LINE_AA, 4)
        mask = cv2.GaussianBlur(mask, (3, 3), 0)  # the dots sit slightly out of focus
        keep = 255 - cv2.multiply(mask, np.full_like(mask, int(round(self._marker_dark * 255))), scale=1.0 / 255.0)
        return cv2.multiply(image, cv2.merge((keep, keep, keep)), scale=1.0 / 255.0)

    def render(self, contact: ContactState, frame_index: int = 0) -> np.ndarray:
        """One tactile frame, uint8 RGB ``(H, W, 3)``."""
        slot = frame_index % _JITTER_LEN
        oriented = self._oriented(contact)
        if oriented.in_contact:
            force = max(float(oriented.force * self.force_gain * (1.0 + self._force_jitter[slot])), 1e-3)
            crop, (x0, y0), centre = self._imprint(oriented, force)
            weight = self._weights(crop, (x0, y0))
            positions = self._markers_rest + self._displacements(oriented, weight, centre, force)
            frame = self._background_u8.copy()
            if crop.size:
                h, w = crop.shape
                depth = crop * np.float32(min(force, 1.3) ** 0.85)  # (h, w): deeper with force
                # Slopes of the indentation reflect the coloured LEDs (the photometric-stereo look).
                slope_scale = 0.125 * self._k  # Sobel/8 is d/dx per frame px; x k -> per reference px
                gx = cv2.Sobel(depth, cv2.CV_32F, 1, 0, ksize=3, scale=slope_scale)
                gy = cv2.Sobel(depth, cv2.CV_32F, 0, 1, ksize=3, scale=slope_scale)
                lit = self._background[y0:y0 + h, x0:x0 + w] * (1.0 + 0.32 * depth)[..., None]
                lit += cv2.transform(cv2.merge((depth, gx, gy)), self._shading)  # (h, w, 3)
                frame[y0:y0 + h, x0:x0 + w] = np.clip(lit + 0.5, 0.0, 255.0).astype(np.uint8)
            frame = self._apply_markers(frame, positions, weight)
        else:
            frame = self._rest_frame
        noise = self._noise_order[slot]
        out = cv2.subtract(cv2.add(frame, self._noise_pos[noise]), self._noise_neg[noise])
        if self.jpeg_quality is not None:
            # The Mini streams MJPG; decode(encode(x)) leaves the same block artefacts.
            bgr = cv2.cvtColor(out, cv2.COLOR_RGB2BGR)
            ok, blob = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
            if ok:
                out = cv2.cvtColor(cv2.imdecode(blob, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        return out
