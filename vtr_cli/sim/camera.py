"""The simulator's stereo camera: a deterministic textured world rendered from the robot's pose.

The world (``[world]`` in the scenario) has three layers, all bound to world coordinates so a
feature seen on the teach pass looks the same from an offset repeat pose:

- a flat ground (z = 0) with a multi-scale texture and pebbles, drawn by one homography of a
  texture map up to ``ground_range_m``;
- boxes (rocks and boulders) scattered beside the route, and optional valley walls: planar faces
  with their own textures, back-faces culled, drawn far to near, each warped only into its
  projected bounding box;
- a far background panorama (hills and sky) at infinity, indexed by azimuth and elevation.

Per pass the image can get an exposure gain and offset and sensor noise (``[camera]``), so a
repeat is never pixel-identical to the teach pass. The pinhole pair is rectified by construction:
two cameras with identical intrinsics and orientation, ``baseline_m`` apart along the robot's y
axis. A fisheye pair (``model = "equidistant"``) has the same poses; each of its images is
resampled from a wider pinhole rendering through OpenCV's fisheye (Kannala-Brandt) model, so
its CameraInfo (``equidistant``, K, D) describes it exactly; rays more than
``FISHEYE_MAX_ANGLE_DEG`` off the axis fall outside the lens's image circle (black).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import SimpleNamespace

import cv2
import numpy as np

from vtr_cli.geometry import compose_planar, rotation_z
from vtr_cli.logs.calib import from_camera_infos
from vtr_cli.logs.writer import camera_info_fields
from vtr_cli.model.camera import StereoCalibration
from vtr_cli.sim.budget import ground_grid
from vtr_cli.sim.route import Route
from vtr_cli.sim.scenario import CameraParams, LightParams, WorldParams
from vtr_cli.sim.sun import Sun, sun_at

FISHEYE_MAX_ANGLE_DEG = 60.0


@dataclass(frozen=True)
class _Face:
    corners: np.ndarray  # 4x3 world points, counter-clockwise seen from outside
    normal: np.ndarray
    texture: int


def _noise_texture(rng: np.random.Generator, h: int, w: int, contrast: float,
                   octaves: tuple[int, ...] = (4, 16, 64), periodic: bool = False) -> np.ndarray:
    """Multi-octave value noise with blobs: plenty of corners at several scales.

    ``periodic``: the texture tiles without seams (noise and blobs wrap around its edges).
    """
    # in place, one float32 image and one temporary at a time (the same arithmetic as the
    # expressions it replaces, so the same texture): a world's ground has millions of cells
    img = np.zeros((h, w), np.float32)
    amp = 1.0
    for cells in octaves:
        small = rng.random((max(2, h * cells // max(h, w)), max(2, cells))).astype(np.float32)
        if periodic:  # upsample the grid with its wrapped neighbours, keep the middle tile
            big = cv2.resize(np.tile(small, (3, 3)), (3 * w, 3 * h),
                             interpolation=cv2.INTER_CUBIC)[h:2 * h, w:2 * w]
        else:
            big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
        np.multiply(big, np.float32(amp), out=big)
        img += big
        del big
        amp *= 0.6
    img -= img.min()
    img /= np.float32(max(float(np.ptp(img)), 1e-6))
    img *= np.float32(120)
    img += np.float32(60)
    out = img
    n_blobs = h * w // 150
    ys, xs = rng.integers(0, h, n_blobs), rng.integers(0, w, n_blobs)
    rs = rng.integers(1, 5, n_blobs)
    vs = rng.uniform(10.0, 245.0, n_blobs)
    shifts = [(dx, dy) for dx in (-w, 0, w) for dy in (-h, 0, h)] if periodic else [(0, 0)]
    for y, x, r, v in zip(ys, xs, rs, vs, strict=True):
        for dx, dy in shifts:
            cv2.circle(out, (int(x) + dx, int(y) + dy), int(r), float(v), -1,
                       lineType=cv2.LINE_AA)
    out -= np.float32(128)
    out *= np.float32(contrast)
    out += np.float32(128)
    if periodic:
        blurred = cv2.GaussianBlur(np.pad(out, 2, mode="wrap"), (3, 3), 0.8)[2:-2, 2:-2]
    else:  # np.pad's "reflect" is OpenCV's BORDER_REFLECT_101: no padded copy needed
        blurred = cv2.GaussianBlur(out, (3, 3), 0.8, borderType=cv2.BORDER_REFLECT_101)
    del out, img
    np.clip(blurred, 0, 255, out=blurred)
    return blurred.astype(np.uint8)


DETAIL_TILE_M = 2.56  # the near-ground detail texture repeats every 2.56 m
DETAIL_FULL_M = 8.0  # it is blended at full weight up to this distance, so a ground point
DETAIL_RANGE_M = 12.0  # looks the same from near and from afar, and fades out by this one


class World:
    """The scenery around a route, generated once from ``WorldParams.seed``."""

    def __init__(self, route: Route, params: WorldParams):
        self.params = params
        rng = np.random.default_rng([params.seed, 1])
        self.x0, self.y0, w, h = ground_grid(route.x_m, route.y_m, params.ground_range_m,
                                             params.ground_res_m)
        self.ground = _noise_texture(rng, h, w, params.texture_contrast,
                                     octaves=(max(4, w // 200), max(8, w // 40), max(16, w // 10),
                                              max(32, w // 4)))
        # fine grain for the near ground, tiled every DETAIL_TILE_M (world-bound like the rest)
        self.detail = _noise_texture(rng, 512, 512, params.texture_contrast,
                                     octaves=(8, 32, 128), periodic=True)
        self.textures = [_noise_texture(rng, 192, 192, params.texture_contrast)
                         for _ in range(12)]
        self.panorama = self._panorama(rng)
        self.faces = self._faces(route, rng)

    def _panorama(self, rng: np.random.Generator) -> np.ndarray:
        """2048 columns = 360 deg of azimuth, 512 rows = +-45 deg of elevation."""
        w, h = 2048, 512
        rows = np.arange(h, dtype=np.float32)[:, None]
        sky = 200 - 40 * (rows / h)
        ridge = np.zeros(w, np.float32)
        for k, a in ((3, 40.0), (7, 25.0), (17, 12.0), (41, 6.0)):
            phase = rng.uniform(0, 2 * np.pi)
            ridge += a * np.sin(np.linspace(0, 2 * np.pi * k, w, endpoint=False) + phase)
        horizon = h // 2 - 20 - ridge  # hills rise up to about 10 deg above the horizon
        hills = _noise_texture(rng, h, w, 1.0, octaves=(8, 48, 256)).astype(np.float32) * 0.6
        self.sky_mask = np.broadcast_to(rows < horizon[None, :], (h, w))
        pano = np.where(self.sky_mask, sky, hills)
        return np.clip(pano, 0, 255).astype(np.uint8)

    def _faces(self, route: Route, rng: np.random.Generator) -> list[_Face]:
        p = self.params
        faces: list[_Face] = []
        lo, hi = p.rock_band_m
        area = route.length_m * 2 * (hi - lo)
        n = rng.poisson(p.rocks_per_100m2 * area / 100.0)
        for _ in range(n):
            i = rng.integers(0, route.x_m.size)
            side = rng.choice([-1.0, 1.0])
            off = side * rng.uniform(lo, hi)
            cx, cy, _ = compose_planar((route.x_m[i], route.y_m[i], route.yaw_rad[i]),
                                       (0.0, off, 0.0))
            size = rng.uniform(0.3, 1.6)
            if _route_distance(route, cx, cy) < lo:  # a bend brought the route near: skip
                continue
            faces += _box(cx, cy, rng.uniform(0, np.pi), size * rng.uniform(0.6, 1.4),
                          size * rng.uniform(0.6, 1.4), size * rng.uniform(0.4, 1.1),
                          int(rng.integers(0, len(self.textures))))
        if p.walls:  # a face every 2 m along the route, wall_offset_m to either side
            stride = max(1, round(2.0 / float(route.distance_m[1] - route.distance_m[0])))
            idx = sorted({*range(0, route.x_m.size, stride), route.x_m.size - 1})
            for side in (-1.0, 1.0):
                off = side * p.wall_offset_m
                pts = [compose_planar((route.x_m[i], route.y_m[i], route.yaw_rad[i]),
                                      (0.0, off, 0.0))[:2] for i in idx]
                for j in range(len(pts) - 1):
                    (ax, ay), (bx, by) = pts[j], pts[j + 1]
                    # inside a bend tighter than the offset the wall would cross the route
                    if min(_route_distance(route, ax, ay),
                           _route_distance(route, bx, by)) < 0.8 * p.wall_offset_m:
                        continue
                    if side < 0:
                        (ax, ay), (bx, by) = (bx, by), (ax, ay)
                    corners = np.array([[ax, ay, 0.0], [bx, by, 0.0], [bx, by, p.wall_height_m],
                                        [ax, ay, p.wall_height_m]])
                    faces.append(_Face(corners, _normal(corners), (j * 5) % len(self.textures)))
        return faces


def _route_distance(route: Route, x: float, y: float) -> float:
    """Distance (m) from (x, y) to the nearest sample of the route."""
    return float(np.sqrt(np.min((route.x_m - x) ** 2 + (route.y_m - y) ** 2)))


def _normal(c: np.ndarray) -> np.ndarray:
    n = np.cross(c[1] - c[0], c[3] - c[0])
    return n / np.linalg.norm(n)


def _box(cx: float, cy: float, yaw: float, lx: float, ly: float, hz: float,
         tex: int) -> list[_Face]:
    pts = [compose_planar((cx, cy, yaw), (dx, dy, 0.0))[:2]
           for dx, dy in ((lx / 2, ly / 2), (-lx / 2, ly / 2), (-lx / 2, -ly / 2),
                          (lx / 2, -ly / 2))]
    faces = []
    for k in range(4):  # vertical faces, outward normals
        (ax, ay), (bx, by) = pts[(k + 1) % 4], pts[k]
        corners = np.array([[ax, ay, 0.0], [bx, by, 0.0], [bx, by, hz], [ax, ay, hz]])
        faces.append(_Face(corners, _normal(corners), tex))
    top = np.array([[x, y, hz] for x, y in pts])
    faces.append(_Face(top, _normal(top), (tex + 1) % 12))
    return faces


# The light model (see vtr_cli.sim.sun for the sun and its irradiances)
NOON = sun_at(LightParams.latitude_deg, LightParams.day_of_year, 12.0)  # today's light
GROUND_ALBEDO = 0.3  # what the ground reflects onto vertical faces (dry soil and gravel)
FACE_ALBEDO = 1.5  # rock faces reflect 1.5x what the ground texture's value does
RELIEF_M_PER_DN = 1.5e-4  # the ground's relief: its texture value as height (4 cm over 255 DN)
SUN_DIAMETER_RAD = math.radians(0.53)  # the sun's disc, seen from the Earth: the penumbra's angle
# a shadow blurred wider than this (Gaussian sigma, ground pixels) is drawn on a coarser grid, of
# 2-4 cells a sigma: a bilinear return errs by under 1 % of the disc there (h^2 / 8 times the
# edge's largest curvature, 0.24 / sigma^2, for a cell of sigma / 2)
SHADOW_FINE_SIGMA_PX = 4.0
# points a cell each way (at most one a ground pixel) at which a coarse shadow's hull is filled:
# its edge kept to a sixteenth of the blur, which moves the mask by under 0.4 / 32 of the disc
COARSE_SUPERSAMPLE = 8
SHADE_STRIP = 256  # rows of the ground shaded at once (Lighting._ground_shade)
SHADE_HALO = 8  # rows beyond a strip its blur (sigma 1: 4 rows) and Sobel (1 row) read
SHADE_SCALE = 64.0  # the per-pixel light factor of the ground, stored as uint8 times this
# the auto-exposure keeps the mean level of the image's lower half (the ground the robot drives
# on, which it localizes against) within this band
EXPOSURE_BAND_DN = (90.0, 170.0)
GAIN_MIN, GAIN_MAX = 0.25, 16.0  # the camera's exposure range about the noon setting
# its exposure time approaches 8x noon's (1/1000 -> 1/125 s: under 8 mm of motion blur at
# 1 m/s), the rest is the sensor's analog gain (exposure_split), which amplifies its noise
EXPOSURE_TIME_MAX = 8.0
# the sensor's electrons per DN at unity analog gain: a full well of about 10,000 e- over
# 255 DN, as in a 4-6 um global-shutter machine-vision pixel; its shot noise is Poisson in them
SENSOR_E_PER_DN = 40.0


def _irradiance(sun: Sun, normal: np.ndarray) -> float:
    """Irradiance (W/m2) on an unshadowed plane of unit ``normal``: the direct sun (Lambert's
    cosine), the isotropic sky over the plane's view of it, ``(1 + n_z) / 2``, and the light
    the ground reflects, ``(1 - n_z) / 2`` (the Liu-Jordan isotropic model)."""
    nz = float(normal[2])
    ground = GROUND_ALBEDO * (sun.direct_w_m2 * max(sun.direction[2], 0.0) + sun.diffuse_w_m2)
    return (sun.direct_w_m2 * max(float(normal @ sun.direction), 0.0)
            + sun.diffuse_w_m2 * (1.0 + nz) / 2.0 + ground * (1.0 - nz) / 2.0)


class Lighting:
    """The light of one pass on a :class:`World`: the sun's shading and shadows baked into the
    world's textures, and the camera's exposure for it.

    A pixel's value is its texture value (the albedo) times its irradiance over the irradiance
    of flat sunlit ground at noon (the default light, :data:`NOON`), times the exposure. The
    ground is shaded by its relief (its texture read as a height field, ``RELIEF_M_PER_DN``)
    and darkened to the sky's light inside the shadows of the boxes and walls (each
    projected onto the ground along the sun's direction, its edge the penumbra of the sun's
    disc); faces are shaded as planes; the sky of the panorama follows the diffuse light, its
    hills the sunlit ground's.

    The camera's auto-exposure sets each frame's gain from its mean level
    (:meth:`frame_gain`). So that a dim hour keeps its 8-bit precision, the textures are
    rendered at ``pass_gain``, the gain sunlit flat ground would need at this hour (noon's
    irradiance over this hour's), and the frame's gain is applied relative to it.
    """

    def __init__(self, world: World, sun: Sun | None = None):
        sun = NOON if sun is None else sun
        self.sun = sun
        up = np.array([0.0, 0.0, 1.0])
        noon = _irradiance(NOON, up)
        lit = _irradiance(sun, up)
        self.pass_gain = float(np.clip(noon / max(lit, 1e-9), GAIN_MIN, GAIN_MAX))
        k = self.pass_gain / noon  # irradiance -> factor on the texture value
        self.face_gain = np.array([FACE_ALBEDO * k * _irradiance(sun, f.normal)
                                   for f in world.faces], np.float32)
        shade = self._ground_shade(world, sun, k)
        lit_ground = np.multiply(world.ground, shade)  # float32, one buffer for both
        self.ground = np.clip(lit_ground, 0, 255, out=lit_ground).astype(np.uint8)
        np.multiply(shade, np.float32(SHADE_SCALE), out=shade)
        self.shade = np.clip(shade, 0, 255, out=shade).astype(np.uint8)
        del lit_ground, shade
        sky = k * sun.diffuse_w_m2 / NOON.diffuse_w_m2 * noon
        self.panorama = np.clip(world.panorama * np.where(world.sky_mask, sky, k * lit),
                                0, 255).astype(np.uint8)

    def _ground_shade(self, world: World, sun: Sun, k: float) -> np.ndarray:
        """The ground's light factor per texture pixel: its relief's Lambertian shading in the
        sun outside the cast shadows, the sky's light everywhere."""
        res = world.params.ground_res_m
        scale = np.float32(RELIEF_M_PER_DN / (8.0 * res))  # Sobel's 3x3 sums 8x the slope
        sx, sy, sz = (np.float32(c) for c in sun.direction)
        h = world.ground.shape[0]
        direct = np.empty(world.ground.shape, np.float32)
        # in strips of rows, each with SHADE_HALO rows of its neighbours (the blur's and the
        # Sobel's reach), so the float32 temporaries are a strip's, not the ground's: the
        # same values as the whole image at once, whose border the strips' outer edges share
        for r0 in range(0, h, SHADE_STRIP):
            r1 = min(r0 + SHADE_STRIP, h)
            a, b = max(r0 - SHADE_HALO, 0), min(r1 + SHADE_HALO, h)
            height = cv2.GaussianBlur(world.ground[a:b].astype(np.float32), (0, 0), 1.0)
            gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3, scale=float(scale))[r0 - a:r1 - a]
            gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3, scale=float(scale))[r0 - a:r1 - a]
            # the normal is (-gx, -gy, 1) / |.|, texture columns along +x and rows along +y
            cos_i = (sz - gx * sx - gy * sy) / np.sqrt(1.0 + gx * gx + gy * gy)
            direct[r0:r1] = np.float32(k * sun.direct_w_m2) * np.maximum(cos_i, 0.0)
        if sun.elevation_deg > 0.0:
            mask = self._shadow_mask(world, sun)
            np.subtract(np.float32(1.0), mask, out=mask)
            direct *= mask
            del mask
        direct += np.float32(k * sun.diffuse_w_m2)
        return direct

    @staticmethod
    def _shadow_mask(world: World, sun: Sun) -> np.ndarray:
        """The share of the sun's disc that a box or wall hides from each ground pixel
        (float32, 0..1).

        Each face's corners are projected onto z = 0 along the sun's rays, and the convex hull of
        them and of the face's own footprint is filled (a box is the union of its faces'
        shadows). Its edge is then softened by the penumbra: the sun's disc
        (``SUN_DIAMETER_RAD``) seen past an edge at height h blurs it over
        ``h * SUN_DIAMETER_RAD / sin(el)`` across the sun's rays and ``1 / sin(el)`` times that
        along them on the ground (blurred here alike in both directions, by a Gaussian at the
        geometric mean of the two). The shadow's outline far from the caster is its top
        edge's, so each face's shadow is blurred at its top's height: millimetres at noon,
        tens of centimetres for a 3 m wall at dusk, so a shadow grows soft as it lengthens.

        A shadow blurred over more than ``SHADOW_FINE_SIGMA_PX`` is drawn on a grid coarser by
        a power of two that keeps its blur 2-4 cells wide (:func:`_coarse_shadows`), then
        interpolated back: the cost of a face no longer grows with its penumbra's width (at
        dawn, 100 m shadows blurred over hundreds of pixels), and a sharper one (every face at
        ordinary sun heights) is drawn on the ground's own pixels as before.
        """
        res = world.params.ground_res_m
        mask = np.zeros(world.ground.shape, np.float32)
        # ground displacement per metre of height (at most 100 m: a sun at the horizon)
        sin_el = max(float(sun.direction[2]), 0.01)
        run = -sun.direction[:2] / sin_el
        h, w = mask.shape
        coarse: dict[int, list[tuple[np.ndarray, float]]] = {}
        for f in world.faces:
            c = f.corners
            pts = c[:, :2] + c[:, 2:3] * run
            pix = np.round((np.vstack([pts, c[:, :2]]) - [world.x0, world.y0]) / res)
            top = float(c[:, 2].max())
            # a uniform disc's edge is close to a Gaussian's of a quarter of its width
            sigma = top * SUN_DIAMETER_RAD / sin_el ** 1.5 / res / 4.0  # px
            if sigma > SHADOW_FINE_SIGMA_PX:
                cell = 2 ** int(math.floor(math.log2(sigma / 2.0)))  # sigma / cell in [2, 4)
                coarse.setdefault(cell, []).append((pix, sigma))
                continue
            pad = int(math.ceil(3.0 * sigma)) + 1
            x0, y0 = np.maximum(pix.min(0).astype(int) - pad, 0)
            x1, y1 = pix.max(0).astype(int) + pad + 1
            x1, y1 = min(int(x1), w), min(int(y1), h)
            if x1 <= x0 or y1 <= y0:
                continue
            patch = np.zeros((y1 - y0, x1 - x0), np.float32)
            hull = cv2.convexHull((pix - [x0, y0]).astype(np.int32))
            cv2.fillConvexPoly(patch, hull, 1.0)
            if sigma > 0.5:
                patch = cv2.GaussianBlur(patch, (0, 0), sigma)
            np.maximum(mask[y0:y1, x0:x1], patch, out=mask[y0:y1, x0:x1])
        for cell, shadows in coarse.items():
            np.maximum(mask, _coarse_shadows(shadows, cell, mask.shape), out=mask)
        return mask

    def frame_gain(self, mean_dn: float) -> float:
        """The auto-exposure's gain for a frame whose mean level is ``mean_dn`` at
        ``pass_gain``: 1 (noon's exposure) while the mean at gain 1 lies within
        ``EXPOSURE_BAND_DN``, else the gain that brings it to the band's nearer edge, within
        the camera's ``GAIN_MIN..GAIN_MAX``."""
        mean = max(mean_dn, 1e-3) / self.pass_gain  # the frame's mean at gain 1
        lo, hi = EXPOSURE_BAND_DN
        return float(np.clip(max(lo / mean, min(1.0, hi / mean)), GAIN_MIN, GAIN_MAX))


def _coarse_shadows(shadows: list[tuple[np.ndarray, float]], cell: int,
                    shape: tuple[int, int]) -> np.ndarray:
    """The union (max) of shadows blurred over ``sigma`` ground pixels (each a hull's corners
    ``pix`` in ground pixels, and its sigma), drawn on a grid of ``cell`` x ``cell`` ground pixels
    and interpolated back onto the ground's ``shape`` (bilinear, pixel centres aligned).

    Each hull is filled at ``COARSE_SUPERSAMPLE`` points a cell each way and averaged (its
    edge's place kept to an eighth of a cell), then blurred by ``sigma / cell`` (2-4 cells):
    the work per face is its shadow's area in cells, whatever the penumbra's width."""
    h, w = shape
    ch, cw = -(-h // cell), -(-w // cell)
    out = np.zeros((ch, cw), np.float32)
    ss = min(COARSE_SUPERSAMPLE, cell)
    fine = cell // ss  # ground pixels a supersample point
    for pix, sigma in shadows:
        s = sigma / cell
        pad = int(math.ceil(3.0 * s)) + 1
        # the hull in cells, pixel centres aligned: ground pixel p is cell (p + 0.5) / cell - 0.5
        q = (pix + 0.5) / cell - 0.5
        x0, y0 = np.maximum(np.floor(q.min(0)).astype(int) - pad, 0)
        x1, y1 = np.ceil(q.max(0)).astype(int) + pad + 1
        x1, y1 = min(int(x1), cw), min(int(y1), ch)
        if x1 <= x0 or y1 <= y0:
            continue
        sup = np.zeros(((y1 - y0) * ss, (x1 - x0) * ss), np.float32)
        corners = (pix + 0.5) / fine - 0.5 - [x0 * ss, y0 * ss]
        if fine == 1:  # the ground's own pixels: filled as a fine shadow is
            cv2.fillConvexPoly(sup, cv2.convexHull(corners.astype(np.int32)), 1.0)
        else:  # 1/16 of a point
            hull = cv2.convexHull(np.round(corners * 16).astype(np.int32))
            cv2.fillConvexPoly(sup, hull, 1.0, shift=4)
        patch = cv2.resize(sup, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        patch = cv2.GaussianBlur(patch, (0, 0), s)
        np.maximum(out[y0:y1, x0:x1], patch, out=out[y0:y1, x0:x1])
    up = cv2.resize(out, (cw * cell, ch * cell), interpolation=cv2.INTER_LINEAR)
    return up[:h, :w]


def _lower_half(height: int, width: int) -> np.ndarray:
    """The auto-exposure's metering mask: the image's lower half (uint8)."""
    mask = np.zeros((height, width), np.uint8)
    mask[height // 2:] = 1
    return mask


class StereoCamera:
    """Renders rectified stereo pairs of a :class:`World` from robot poses, in the pass's
    :class:`Lighting` (the default noon light without one)."""

    def __init__(self, world: World, params: CameraParams, light: Lighting | None = None):
        self.world = world
        self.params = params
        self.light = Lighting(world) if light is None else light
        self.exposure_gain = 1.0  # the total gain of the last pair rendered
        self._meter_mask = _lower_half(params.height, params.width)  # what the exposure meters
        self.K = params.K
        self.R_ob = params.R_optical_base()
        w, h = params.width, params.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(self.K).T.astype(np.float32)
        rb = rays @ self.R_ob.astype(np.float32)  # each pixel's ray in base_link (row vectors)
        horizontal = np.hypot(rb[..., 0], rb[..., 1])
        # the robot only yaws, so a pixel's elevation, and whether its ray meets the ground
        # within range, never change; its azimuth shifts by the yaw
        pano_h, pano_w = world.panorama.shape
        self._pano_per_rad = pano_w / (2 * math.pi)
        self._pano_x0 = (-np.arctan2(rb[..., 1], rb[..., 0]) * self._pano_per_rad).astype(
            np.float32)
        self._pano_y = (pano_h / 2 - np.arctan2(rb[..., 2], horizontal) * pano_h / (math.pi / 2)
                        ).astype(np.float32)
        height = params.height_m
        self._ground_mask = rb[..., 2] < -height / world.params.ground_range_m * horizontal
        # distance along the ground of each pixel (yaw-invariant too): where detail is blended
        with np.errstate(divide="ignore", invalid="ignore"):
            ground_dist = np.where(rb[..., 2] < 0, height * horizontal / -rb[..., 2], np.inf)
        weight = np.clip((DETAIL_RANGE_M - ground_dist) / (DETAIL_RANGE_M - DETAIL_FULL_M),
                         0.0, 1.0)
        rows = np.flatnonzero(weight.max(axis=1) > 0)
        self._detail_top = int(rows[0]) if rows.size else params.height
        self._detail_w = (0.7 / SHADE_SCALE * weight[self._detail_top:]).astype(np.float32)
        self._bank: np.ndarray | None = None

    def pose_matrices(self, x_m: float, y_m: float, yaw_rad: float, side: str
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Rotation world -> optical and the camera centre in the world."""
        R_wb = rotation_z(yaw_rad)
        centre = np.array([x_m, y_m, 0.0]) + R_wb @ self.params.camera_in_base(side)
        return self.R_ob @ R_wb.T, centre

    def render(self, x_m: float, y_m: float, yaw_rad: float, side: str) -> np.ndarray:
        """One noiseless 8-bit image of the camera ``side`` at robot pose (x, y, yaw)."""
        p = self.params
        world = self.world
        R_cw, C = self.pose_matrices(x_m, y_m, yaw_rad, side)
        # background at infinity: the panorama column shifts with the yaw (wrapping around)
        shift = (-yaw_rad * self._pano_per_rad) % world.panorama.shape[1]
        light = self.light
        img = cv2.remap(light.panorama, self._pano_x0 + np.float32(shift), self._pano_y,
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        # ground: homography from texture pixels to image, where the ray hits z=0 in range
        t = -R_cw @ C
        H_world = self.K @ np.column_stack([R_cw[:, 0], R_cw[:, 1], t])
        A = np.array([[world.params.ground_res_m, 0, world.x0],
                      [0, world.params.ground_res_m, world.y0], [0, 0, 1.0]])
        ground = cv2.warpPerspective(light.ground, H_world @ A, (p.width, p.height),
                                     flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        top = self._detail_top
        if top < p.height:  # near-ground grain, warped only into the rows that show it
            tile = world.detail.shape[0] / DETAIL_TILE_M
            A_d = np.array([[1 / tile, 0, 0], [0, 1 / tile, 0], [0, 0, 1.0]])
            shift = np.array([[1, 0, 0], [0, 1, -top], [0, 0, 1.0]])
            detail = cv2.warpPerspective(world.detail, shift @ H_world @ A_d,
                                         (p.width, p.height - top), flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_WRAP)
            # the grain takes the light of the ground under it (relief shading, shadows)
            shade = cv2.warpPerspective(light.shade, shift @ H_world @ A,
                                        (p.width, p.height - top), flags=cv2.INTER_NEAREST,
                                        borderMode=cv2.BORDER_REPLICATE)
            near = ground[top:].astype(np.float32)
            near += (detail.astype(np.float32) - 128.0) * self._detail_w * shade
            ground[top:] = np.clip(near, 0, 255).astype(np.uint8)
        np.copyto(img, ground, where=self._ground_mask)
        self._draw_faces(img, R_cw, C)
        return img

    def _draw_faces(self, img: np.ndarray, R_cw: np.ndarray, C: np.ndarray) -> None:
        p = self.params
        rng_max = self.world.params.ground_range_m + 6.0
        todo = []
        for k, f in enumerate(self.world.faces):
            centre = f.corners.mean(0)
            d = centre - C
            dist = float(np.linalg.norm(d))
            if dist > rng_max or float(f.normal @ d) >= 0:  # too far, or facing away
                continue
            cam = (f.corners - C) @ R_cw.T
            if np.any(cam[:, 2] < 0.2):  # partly behind the camera: skip (near clip)
                continue
            uv = cam[:, :2] / cam[:, 2:3] * self.K[0, 0] + self.K[:2, 2]
            x0, y0 = np.floor(uv.min(0)).astype(int)
            x1, y1 = np.ceil(uv.max(0)).astype(int)
            if x1 < 0 or y1 < 0 or x0 >= p.width or y0 >= p.height:
                continue
            todo.append((dist, (k, f), uv, (max(x0, 0), max(y0, 0), min(x1, p.width - 1),
                                       min(y1, p.height - 1))))
        todo.sort(key=lambda e: -e[0])
        for _, (k, f), uv, (x0, y0, x1, y1) in todo:
            tex = self.world.textures[f.texture]
            th, tw = tex.shape
            side = np.linalg.norm(f.corners[1] - f.corners[0])
            up = np.linalg.norm(f.corners[3] - f.corners[0])
            # texture repeats every 1.5 m of face, so its scale is the same on every face
            sx, sy = side / 1.5 * tw, up / 1.5 * th
            src = np.float32([[0, sy], [sx, sy], [sx, 0], [0, 0]])
            dst = np.float32(uv - [x0, y0])
            H = cv2.getPerspectiveTransform(src, dst)
            size = (x1 - x0 + 1, y1 - y0 + 1)
            patch = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_WRAP)
            patch = cv2.convertScaleAbs(patch, alpha=float(self.light.face_gain[k]))
            mask = np.zeros((size[1], size[0]), np.uint8)
            cv2.fillConvexPoly(mask, np.round(dst).astype(np.int32), 1)
            roi = img[y0:y1 + 1, x0:x1 + 1]
            np.copyto(roi, patch, where=mask.astype(bool))

    def render_pair(self, x_m: float, y_m: float, yaw_rad: float,
                    rng: np.random.Generator | None = None, gain: float = 1.0,
                    offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Left and right images; with ``rng`` the pass's exposure and sensor noise are added.

        The auto-exposure meters the pair's mean and sets the frame's exposure
        (:meth:`Lighting.frame_gain`, ``exposure_gain``); its analog gain (``noise_gain``)
        amplifies the sensor's read and photon shot noise, so low light brings more noise.
        """
        pair = [self.render(x_m, y_m, yaw_rad, s) for s in ("left", "right")]
        mean = float(np.mean([cv2.mean(img, self._meter_mask)[0] for img in pair]))
        self.exposure_gain = self.light.frame_gain(mean)
        boost = self.exposure_gain / self.light.pass_gain  # on the textures' exposure
        if rng is None and gain == 1.0 and offset == 0.0 and boost == 1.0:
            return pair[0], pair[1]
        out = []
        lut = np.clip(np.arange(256) * (gain * boost) + offset, 0, 255).astype(np.uint8)
        if boost < 1.0:  # what saturated at the textures' exposure is brighter still
            lut[255] = 255
        sigma = noise_sigma_lut(self.params.noise_dn, self.noise_gain)
        for img in pair:
            f = cv2.LUT(img, lut)  # exposure of this pass and frame
            if rng is not None:
                # sensor noise: one of a bank of unit Gaussian frames, at a random row shift,
                # scaled per pixel by the read and shot noise of its level
                bank = self._noise_bank(rng)
                k = int(rng.integers(0, bank.shape[0]))
                shift = int(rng.integers(0, img.shape[0]))
                noise = np.roll(bank[k], shift, axis=0)
                noise *= cv2.LUT(f, sigma)
                f = cv2.add(f, noise, dtype=cv2.CV_8U)
            out.append(f)
        return out[0], out[1]

    @property
    def noise_gain(self) -> float:
        """The sensor's analog gain in the last pair's exposure: what its noise is amplified by
        (:func:`exposure_split`)."""
        return exposure_split(self.exposure_gain)[1]

    def _noise_bank(self, rng: np.random.Generator) -> np.ndarray:
        """Four frames of unit Gaussian noise (float32), drawn once per camera."""
        if self._bank is None:
            shape = (4, self.params.height, self.params.width)
            self._bank = rng.standard_normal(shape).astype(np.float32)
        return self._bank


def exposure_split(gain: float) -> tuple[float, float]:
    """(exposure time, analog gain) of a total exposure ``gain`` (both relative to noon's):
    the time follows the gain and bends smoothly towards ``EXPOSURE_TIME_MAX``,
    ``t = g / sqrt(1 + (g / T)^2)``, and the analog gain makes up the rest,
    ``sqrt(1 + (g / T)^2)`` (at least 1), so the noise rises smoothly as the light falls,
    with no switch from one to the other."""
    analog = math.sqrt(1.0 + (gain / EXPOSURE_TIME_MAX) ** 2)
    return gain / analog, analog


def noise_sigma_lut(read_dn: float, analog_gain: float) -> np.ndarray:
    """The sensor noise's sigma (DN, float32) for each output level 0..255 at ``analog_gain``:
    the read noise (``read_dn`` at unity gain) and the photon shot noise of the electrons that
    made the level, both amplified by the analog gain:
    ``sqrt((read_dn G)^2 + DN G / SENSOR_E_PER_DN)``."""
    dn = np.arange(256, dtype=np.float64)
    return np.sqrt((read_dn * analog_gain) ** 2 + dn * analog_gain / SENSOR_E_PER_DN
                   ).astype(np.float32)


class FisheyeStereoCamera(StereoCamera):
    """A fisheye pair: each image remapped from a pinhole rendering (same centre and focal
    length, wide enough for every ray within the image circle) through the fisheye model."""

    def __init__(self, world: World, params: CameraParams, light: Lighting | None = None):
        self.world, self.params, self._bank = world, params, None
        self.light = Lighting(world) if light is None else light
        self.exposure_gain = 1.0
        w, h = params.width, params.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
        ray = cv2.fisheye.undistortPoints(pix, params.K, np.asarray(params.distortion)
                                          ).reshape(h, w, 2)  # tan(theta) along the azimuth
        inside = np.degrees(np.arctan(np.hypot(ray[..., 0], ray[..., 1]))) \
            <= FISHEYE_MAX_ANGLE_DEG
        inside &= np.all(np.isfinite(ray), axis=-1)
        f = params.fx_px
        half = np.ceil(f * np.abs(ray[inside]).max(axis=0)) + 2  # px, x and y
        wide = replace(params, width=int(2 * half[0]), height=int(2 * half[1]), model="pinhole")
        self._pinhole = StereoCamera(world, wide, self.light)
        self._meter_mask = _lower_half(h, w) & inside.astype(np.uint8)  # in the image circle
        cx, cy = (wide.width - 1) / 2.0, (wide.height - 1) / 2.0
        self._map_x = np.where(inside, f * ray[..., 0] + cx, -1.0).astype(np.float32)
        self._map_y = np.where(inside, f * ray[..., 1] + cy, -1.0).astype(np.float32)

    def render(self, x_m: float, y_m: float, yaw_rad: float, side: str) -> np.ndarray:
        wide = self._pinhole.render(x_m, y_m, yaw_rad, side)
        return cv2.remap(wide, self._map_x, self._map_y, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def stereo_camera(world: World, params: CameraParams, light: Lighting | None = None
                  ) -> StereoCamera:
    """The scenario's stereo camera: pinhole, or fisheye for ``model = "equidistant"``."""
    return FisheyeStereoCamera(world, params, light) if params.model == "equidistant" \
        else StereoCamera(world, params, light)


def camera_info_pair(params: CameraParams) -> tuple[dict, dict]:
    """The CameraInfo fields (no header) of the left and right camera, as a stereo calibration
    describes them: K, D, R = I (the cameras are parallel), P with the right's -fx * baseline."""
    K = params.K
    fx, cx, cy = params.fx_px, K[0, 2], K[1, 2]
    pair = (camera_info_fields(params.width, params.height, fx, fx, cx, cy),
            camera_info_fields(params.width, params.height, fx, fx, cx, cy,
                               -fx * params.baseline_m))
    if params.model == "equidistant":
        for info in pair:
            info.update(distortion_model="equidistant", d=[float(k) for k in params.distortion])
    return pair


def sim_calibration(params: CameraParams, fov_deg: float | None = None) -> StereoCalibration:
    """The calibration vtr resolves from the recorded CameraInfo of this camera."""
    left, right = (SimpleNamespace(**info) for info in camera_info_pair(params))
    return from_camera_infos(left, right, "simulator left", "simulator right", False,
                             fov_deg=fov_deg if params.model == "equidistant" else None)
