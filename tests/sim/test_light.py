"""The simulator's light (issue 15): shading, cast shadows, auto-exposure, the [light] keys."""

import math

import cv2
import numpy as np
import pytest

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.errors import ScenarioError
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.sim import camera as cam_mod
from vtr_cli.sim.camera import Lighting, StereoCamera, World, _box, sim_calibration
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.robot import RobotState
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import LightParams, parse_scenario
from vtr_cli.sim.sun import sun_at
from vtr_cli.vision.features import StereoFeatures
from vtr_cli.vision.reloc import Relocalizer

BARE = SMALL_SCENARIO + "[world]\nrocks_per_100m2 = 0.0\nwalls = false\n"
BOX_XY, BOX_H = (4.0, -4.0), 1.0  # a 1 m cube 4 m right of the route's first leg


@pytest.fixture(scope="module")
def one_box():
    """A world with one box and nothing else that casts a shadow."""
    sc = parse_scenario(BARE)
    world = World(build_route(sc.segments), sc.world)
    world.faces = _box(*BOX_XY, 0.0, 1.0, 1.0, BOX_H, 0)
    return sc, world


def _ground_px(world: World, x: float, y: float) -> tuple[int, int]:
    res = world.params.ground_res_m
    return round((y - world.y0) / res), round((x - world.x0) / res)


def _lit_ratio(light: Lighting, world: World, x: float, y: float) -> float:
    """The light's factor on the ground texture around (x, y): lit over unlit, 5x5 pixels."""
    r, c = _ground_px(world, x, y)
    lit = light.ground[r - 2:r + 3, c - 2:c + 3].astype(float)
    raw = world.ground[r - 2:r + 3, c - 2:c + 3].astype(float)
    return float(lit.sum() / raw.sum())


def test_the_shadow_of_a_box_moves_and_lengthens_with_the_sun(one_box):
    """Ground half the box's shadow length (h / tan el) from the box, away from the sun, is in
    shadow: lit only by the sky (its share of the light, diffuse over direct sin el plus
    diffuse); the same spot on the sunward side is in the sun. In the morning the shadow falls
    west, in the afternoon east, and at 18:00 it is longer than at noon."""
    sc, world = one_box
    tips = {}
    for hour in (9.0, 12.0, 15.0, 18.0):
        sun = sun_at(50.0, 172, hour)
        light = Lighting(world, sun)
        away = -sun.direction[:2] / np.linalg.norm(sun.direction[:2])
        length = BOX_H / math.tan(math.radians(sun.elevation_deg))
        sky_share = sun.diffuse_w_m2 / (sun.diffuse_w_m2 + sun.direct_w_m2 * sun.direction[2])
        mid = np.add(BOX_XY, away * (0.5 + length / 2))  # beyond the box's half-width
        sunward = np.add(BOX_XY, -away * (0.5 + length / 2))
        shadow, lit = _lit_ratio(light, world, *mid), _lit_ratio(light, world, *sunward)
        # the relief shades the sunlit ground by up to a few per cent (its slopes are small)
        assert shadow / lit == pytest.approx(sky_share, rel=0.1), hour
        assert lit == pytest.approx(1.0, rel=0.1), hour  # the exposure keeps sunlit ground
        tips[hour] = (away, length)
    assert tips[9.0][0][0] < 0 < tips[15.0][0][0]  # west in the morning, east after noon
    assert tips[18.0][1] > 2 * tips[12.0][1]
    # a spot in the box's shadow at 18:00 is in the sun at noon
    away, length = tips[18.0]
    spot = np.add(BOX_XY, away * (0.5 + 0.75 * length))
    assert _lit_ratio(Lighting(world, sun_at(50.0, 172, 12.0)), world, *spot) > 0.9
    assert _lit_ratio(Lighting(world, sun_at(50.0, 172, 18.0)), world, *spot) < 0.5


def _penumbra_m(world: World, sun, height_m: float) -> float:
    """The 5-95 % width (m) of the far edge of the shadow of a 1 m x 1 m box ``height_m`` tall
    at BOX_XY, measured along the sun's azimuth on the shadow mask."""
    world.faces = _box(*BOX_XY, 0.0, 1.0, 1.0, height_m, 0)
    mask = Lighting._shadow_mask(world, sun)
    away = -sun.direction[:2] / np.linalg.norm(sun.direction[:2])
    length = height_m / math.tan(math.radians(sun.elevation_deg))
    step = world.params.ground_res_m / 4.0
    ds = np.arange(0.5, length + 2.0, step)
    rows, cols = zip(*(_ground_px(world, *np.add(BOX_XY, away * d)) for d in ds), strict=True)
    assert max(rows) < mask.shape[0] and max(cols) < mask.shape[1]  # the tip is on the ground
    m = mask[np.array(rows), np.array(cols)]
    assert m[0] > 0.99 and m[-1] < 0.01  # full shadow by the box, full sun beyond the tip
    return float(np.sum((m > 0.05) & (m < 0.95)) * step)


def test_the_penumbra_widens_with_the_casters_height_and_as_the_sun_sinks():
    """The sun's disc (0.53 deg) softens a shadow's edge over a width that grows with the
    distance from the casting edge to the ground: h / sin(el) along the ray. The far edge of a
    box's shadow, cast by its top, is about 3x wider for a 3 m box than for a 1 m one, wider at
    18:00 than at 16:00, and sharp at noon (under one ground pixel: 4 mm for a 1 m box). Its
    width lies within what a disc allows: at most the penumbra's width along the rays on the
    ground, ``h * 0.53 deg / sin(el)^2``, and, where the ground's pixels resolve it, at least
    half its width across them, ``h * 0.53 deg / sin(el)``."""
    sc = parse_scenario(BARE)
    world = World(build_route(sc.segments), sc.world)
    theta = math.radians(0.53)
    noon, four, six = (sun_at(50.0, 172, h) for h in (12.0, 16.0, 18.0))
    assert _penumbra_m(world, noon, 1.0) < world.params.ground_res_m
    widths = {}
    for sun in (four, six):
        sin_el = math.sin(math.radians(sun.elevation_deg))
        for h in (1.0, 3.0):
            w = widths[sun.elevation_deg, h] = _penumbra_m(world, sun, h)
            across = h * theta / sin_el
            assert w <= across / sin_el, (sun, h, w)
            if across >= 2 * world.params.ground_res_m:  # resolved by the ground's pixels
                assert w >= 0.5 * across, (sun, h, w)
    e4, e6 = four.elevation_deg, six.elevation_deg
    assert widths[e6, 3.0] > widths[e4, 3.0]
    assert 2.0 < widths[e6, 3.0] / widths[e6, 1.0] < 4.0, widths


def test_face_brightness_follows_the_cosine_of_incidence(one_box):
    """Two vertical faces of the box differ in light only by the direct sun's share, which
    is the sun's irradiance times the cosine of its incidence: cos(el) cos(az_sun - az_face)
    (the face's outward azimuth), zero for a face turned away."""
    _, world = one_box
    for hour in (8.0, 12.0, 17.0):
        sun = sun_at(50.0, 172, hour)
        light = Lighting(world, sun)
        noon = cam_mod._irradiance(cam_mod.NOON, np.array([0.0, 0.0, 1.0]))
        k = cam_mod.FACE_ALBEDO * light.pass_gain / noon
        sides = [(f, g) for f, g in zip(world.faces, light.face_gain, strict=True)
                 if abs(f.normal[2]) < 1e-9]
        assert len(sides) == 4
        base = min(g for _, g in sides)  # a face the sun does not reach: sky and ground only
        for f, g in sides:
            az = math.atan2(f.normal[0], f.normal[1])  # from north, clockwise
            cos_i = math.cos(math.radians(sun.elevation_deg)) * math.cos(
                math.radians(sun.azimuth_deg) - az)
            assert g - base == pytest.approx(k * sun.direct_w_m2 * max(cos_i, 0.0), rel=1e-4,
                                             abs=1e-6), (hour, f.normal)


def test_auto_exposure_gain_and_noise_rise_towards_dusk():
    """The camera's exposure rises as the light falls (noon's sunlit ground needs none: 1),
    within its range; its analog gain amplifies the sensor's read and shot noise: the noise
    measured on a frame (the noisy render less the noiseless one), in bins of the clean
    level, has the sigma of the sensor model at that level, sqrt((noise_dn G)^2 + DN G / e),
    within 15 % (the output is rounded to whole DN, which adds 1/12 DN^2)."""
    sc = parse_scenario(SMALL_SCENARIO)
    world = World(build_route(sc.segments), sc.world)
    gains, sigmas = [], []
    for hour in (12.0, 16.0, 18.0, 19.5):
        cam = StereoCamera(world, sc.camera, Lighting(world, sun_at(50.0, 172, hour)))
        noisy = cam.render_pair(1.0, 0.0, 0.0, np.random.default_rng(5))[0].astype(float)
        gains.append(cam.exposure_gain)
        _, analog = cam_mod.exposure_split(cam.exposure_gain)
        assert cam.noise_gain == analog >= 1.0
        boost = cam.exposure_gain / cam.light.pass_gain  # the clean frame at this exposure
        raw = cam.render(1.0, 0.0, 0.0, "left")
        clean = np.floor(np.clip(raw * boost, 0, 255))  # what the exposure's table gives
        for lo, hi in ((40, 80), (80, 130), (130, 200)):
            inside = (clean >= lo) & (clean < hi) & (raw < 255)  # saturated: brighter still
            if inside.sum() < 2000:
                continue
            level = float(np.mean(clean[inside]))
            expected = math.sqrt((sc.camera.noise_dn * analog) ** 2
                                 + level * analog / cam_mod.SENSOR_E_PER_DN + 1.0 / 12.0)
            got = float(np.std((noisy - clean)[inside]))
            assert got == pytest.approx(expected, rel=0.15), (hour, lo, got, expected)
        sigmas.append(float(np.std((noisy - clean)[(clean > 30) & (clean < 225) & (raw < 255)])))
    assert gains[0] == pytest.approx(1.0, abs=0.01)
    assert gains == sorted(gains), gains
    # at 19:30 sunlit ground has a twentieth of noon's light, shadowed ground under a thirtieth
    assert 3.0 < gains[-1] <= cam_mod.GAIN_MAX
    assert sigmas[-1] > 1.3 * sigmas[0]  # dusk is noisier than noon


def test_the_exposure_is_split_smoothly_between_time_and_gain():
    """The exposure's split into time and analog gain is continuous and smooth: the time
    never exceeds EXPOSURE_TIME_MAX, the gain never falls below 1, their product is the
    exposure, and neither jumps from one step of 1 % of the exposure to the next by more than
    the step itself (a switch from time to gain would jump the gain's slope from 0 to 1)."""
    gains = np.geomspace(cam_mod.GAIN_MIN, cam_mod.GAIN_MAX, 400)
    split = np.array([cam_mod.exposure_split(float(g)) for g in gains])
    t, analog = split[:, 0], split[:, 1]
    assert np.allclose(t * analog, gains)
    assert np.all(t <= cam_mod.EXPOSURE_TIME_MAX) and np.all(analog >= 1.0)
    assert np.all(np.diff(t) > 0) and np.all(np.diff(analog) > 0)
    # the log-slope of the gain, d ln G / d ln g, changes by under 2 % between neighbours:
    # a switch at EXPOSURE_TIME_MAX would change it by 1 within one step
    slope = np.diff(np.log(analog)) / np.diff(np.log(gains))
    assert np.max(np.abs(np.diff(slope))) < 0.02


def test_an_hour_out_of_daylight_is_refused():
    """The teach hour, a trial's hour and --time-of-day are checked against sunrise and
    sunset (04:00-20:00 at the default 50 N, midsummer), naming the trial and the hour."""
    with pytest.raises(ScenarioError, match=r"teach pass would run at 21.00 h.*after sunset"):
        parse_scenario(SMALL_SCENARIO + "[light]\ntime_of_day_h = 21.0\n")
    sc = parse_scenario(SMALL_SCENARIO + "[light]\ntime_of_day_h = 11.0\nhours_per_trial = 1.0\n")
    assert PassCamera(sc, 8).time_of_day_h == 19.0
    with pytest.raises(ScenarioError, match=r"trial 10 would run at 21.00 h.*after sunset"):
        PassCamera(sc, 10)
    with pytest.raises(ScenarioError, match=r"trial 1 would run at 3.00 h solar time "
                                            r"\(--time-of-day\), before sunrise"):
        PassCamera(sc, 1, 3.0)
    with pytest.raises(ScenarioError, match=r"polar night"):
        parse_scenario(SMALL_SCENARIO + "[light]\nlatitude_deg = 75.0\nday_of_year = 355\n")


def test_light_keys_are_validated_like_every_other():
    with pytest.raises(ScenarioError, match=r"\[light\] time_of_day is not a known key.*"
                                            r"time_of_day_h"):
        parse_scenario(SMALL_SCENARIO + "[light]\ntime_of_day = 11.0\n")
    with pytest.raises(ScenarioError, match=r"\[light\] latitude_deg must be <= 90"):
        parse_scenario(SMALL_SCENARIO + "[light]\nlatitude_deg = 95.0\n")
    with pytest.raises(ScenarioError, match=r"\[light\] day_of_year must be an integer"):
        parse_scenario(SMALL_SCENARIO + "[light]\nday_of_year = 17.5\n")


def test_cli_time_of_day_refused_before_any_work(tmp_path):
    """--time-of-day out of daylight exits 1 with one line and writes no log; out of 0-24 or
    not finite it is a usage error (2); on a recorded log it is refused (2)."""
    (tmp_path / "s.toml").write_text(SMALL_SCENARIO)
    out = tmp_path / "x.mcap"
    one_line_error(vtr("sim", "record", tmp_path / "s.toml", "--out", out, "--time-of-day",
                       "22"), 1, "the teach pass would run at 22.00 h", "after sunset")
    assert not out.exists()
    assert vtr("sim", "record", tmp_path / "s.toml", "--out", out, "--time-of-day",
               "nan").returncode == 2
    assert vtr("sim", "record", tmp_path / "s.toml", "--out", out, "--time-of-day",
               "25").returncode == 2
    one_line_error(vtr("repeat", "--sim", tmp_path / "s.toml", "--map", tmp_path / "m",
                       "--trial", "2", "--time-of-day", "2.5"), 1,
                   "trial 2 would run at 2.50 h", "before sunrise")
    p = vtr("repeat", tmp_path / "s.toml", "--map", tmp_path / "m", "--trial", "1",
            "--time-of-day", "12")  # a LOG (any file) with the simulator's option
    assert p.returncode == 2 and "--time-of-day" in p.stderr


def test_the_light_is_deterministic_and_noon_without_a_light_section():
    """Two cameras of one pass render the same dusk pair; without [light] a pass is lit by
    the default noon sun, the light of a camera made without one."""
    sc = parse_scenario(SMALL_SCENARIO + "[light]\ntime_of_day_h = 18.5\n")
    st = RobotState(2.0, 0.1, 0.05)
    a, b = PassCamera(sc, 0)(0.0, st), PassCamera(sc, 0)(0.0, st)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    plain = parse_scenario(SMALL_SCENARIO)
    pc = PassCamera(plain, 0)
    assert pc.time_of_day_h == 12.0
    world = World(build_route(plain.segments), plain.world)
    ref = StereoCamera(world, plain.camera).render_pair(2.0, 0.1, 0.05)
    np.testing.assert_array_equal(pc.camera.render_pair(2.0, 0.1, 0.05)[0], ref[0])
    assert not np.array_equal(a[0], pc(0.0, st)[0])


def test_noon_light_keeps_the_ground_as_it_was():
    """At the default noon, sunlit ground is the texture itself (light factor 1 on flat
    ground, by the definition of the exposure); the relief, whose slopes are a few per cent,
    moves the median pixel by at most 2 DN."""
    sc = parse_scenario(BARE)
    world = World(build_route(sc.segments), sc.world)
    light = Lighting(world)
    diff = np.abs(light.ground.astype(int) - world.ground.astype(int))
    assert np.median(diff) <= 2


def test_teach_only_inliers_fall_with_every_hour_after_the_teach():
    """The light changes gradually (issue 15): frames of a small pass 0.1 m beside the taught
    path, relocalized against keyframes taken at 11:00, keep fewer inliers (median over the
    pass) at every later hour: the sun's relief shading strengthens and turns with it, the
    light falls and the noise rises. A light that stopped changing with the hour, or an hour
    that looked more like noon than the one before, breaks the order."""
    sc = parse_scenario(SMALL_SCENARIO)
    route = build_route(sc.segments)
    world = World(route, sc.world)
    p = sc.camera
    cal = sim_calibration(p)
    features = StereoFeatures(cal, parallel=False)
    T_base_cam = np.eye(4)
    T_base_cam[:3, :3], T_base_cam[:3, 3] = p.R_optical_base().T, p.camera_in_base("left")
    reloc = Relocalizer(type("NoMap", (), {"keyframes": {}, "vertices": None})(), cal,
                        T_base_cam)
    poses = range(0, route.x_m.size, 30)

    def frames(hour: float, off_m: float) -> list:
        cam = StereoCamera(world, p, Lighting(world, sun_at(50.0, 172, hour)))
        out = []
        for i in poses:
            x, y, yaw = route.x_m[i], route.y_m[i], route.yaw_rad[i]
            out.append(features(*cam.render_pair(x - off_m * math.sin(yaw),
                                                 y + off_m * math.cos(yaw), yaw,
                                                 np.random.default_rng(i))))
        return out

    taught = [Keyframe.from_points(q, q.xyz @ T_base_cam[:3, :3].T + T_base_cam[:3, 3])
              for q in frames(11.0, 0.0)]
    medians = []
    for hour in (11.0, 14.0, 17.0, 19.0):
        inl = [0 if (r := reloc.against(q, kf)) is None else r.inliers
               for q, kf in zip(frames(hour, 0.1), taught, strict=True)]
        medians.append(float(np.median(inl)))
    assert np.all(np.diff(medians) < 0), medians


def _full_resolution_mask(world: World, sun) -> tuple[np.ndarray, float]:
    """The shadow mask as the simulator drew it before dawn was bounded: every face's hull
    filled and blurred on the ground's own pixels (exact, its cost growing with the blur); and
    the widest blur (Gaussian sigma, ground pixels)."""
    res = world.params.ground_res_m
    mask = np.zeros(world.ground.shape, np.float32)
    sin_el = max(float(sun.direction[2]), 0.01)
    run = -sun.direction[:2] / sin_el
    h, w = mask.shape
    widest = 0.0
    for f in world.faces:
        c = f.corners
        pix = np.round((np.vstack([c[:, :2] + c[:, 2:3] * run, c[:, :2]])
                        - [world.x0, world.y0]) / res)
        sigma = float(c[:, 2].max()) * cam_mod.SUN_DIAMETER_RAD / sin_el ** 1.5 / res / 4.0
        widest = max(widest, sigma)
        pad = int(math.ceil(3.0 * sigma)) + 1
        x0, y0 = np.maximum(pix.min(0).astype(int) - pad, 0)
        x1, y1 = np.minimum(pix.max(0).astype(int) + pad + 1, [w, h])
        if x1 <= x0 or y1 <= y0:
            continue
        patch = np.zeros((y1 - y0, x1 - x0), np.float32)
        cv2.fillConvexPoly(patch, cv2.convexHull((pix - [x0, y0]).astype(np.int32)), 1.0)
        if sigma > 0.5:
            patch = cv2.GaussianBlur(patch, (0, 0), sigma)
        np.maximum(mask[y0:y1, x0:x1], patch, out=mask[y0:y1, x0:x1])
    return mask, widest


@pytest.mark.parametrize("hour", [12.0, 8.0, 4.3, 4.1, 3.95])
def test_a_wide_penumbra_drawn_coarse_is_the_full_resolution_one(hour):
    """Dawn's shadows (100 m long, blurred over hundreds of pixels) are drawn on a coarser grid
    (issue 15's left-alone defect: minutes before a step at 3.95 h); the mask stays the one the
    ground's own pixels give. At noon and 8:00 no shadow is that wide: the same. Near sunrise
    it is within 0.035 of the disc: bilinear return at a cell of at most half the blur errs by
    under 0.008 (h^2 / 8 times the blurred edge's largest curvature, 0.24 / sigma^2), and a
    hull's edge placed to half a fill point, a sixteenth of the blur at most (exact where a
    fill point is a ground pixel), by under that times the edge's steepest slope, 0.4 / sigma:
    0.025; 0.033 in all."""
    # 5 cm ground pixels: the full-resolution reference's blur (up to 46 px) stays affordable
    sc = parse_scenario(BARE + "ground_res_m = 0.05\n")
    world = World(build_route(sc.segments), sc.world)
    # boxes 0.3-1 m tall beside the route, two whose shadows overlap
    world.faces = [f for i, (x, y, hz) in enumerate([(4.0, -4.0, 1.0), (6.0, 3.0, 0.3),
                                                    (4.6, -3.6, 0.6)])
                   for f in _box(x, y, 0.3 * i, 0.8, 0.6, hz, i)]
    sun = sun_at(LightParams.latitude_deg, LightParams.day_of_year, hour)
    got, (want, sigma) = Lighting._shadow_mask(world, sun), _full_resolution_mask(world, sun)
    # a shadow cut by the ground's edge is blurred with a reflection of itself there, each way
    # at its own cut (the camera draws 2 m short of the edge): compared beyond the blur's reach
    m = int(3.0 * sigma) + 2
    got, want = got[m:-m, m:-m], want[m:-m, m:-m]
    assert want.max() > 0.3  # a shadow is there (at dawn a small box's is all penumbra)
    tol = 1e-6 if hour >= 8.0 else 0.035
    assert np.abs(got - want).max() <= tol, hour
