"""The simulator's forward stereo camera (ZED 2i-like): left/right RGB, left depth, water mask.

Source: sphere tracing after Hart, "Sphere Tracing", The Visual Computer 12(10), 1996;
stereo depth noise sigma_z = z^2 sigma_d / (f B) after Gallup et al., "Variable
Baseline/Resolution Stereo", CVPR 2008.

Geometry (DESIGN "Frames" and "Files"): the vehicle description's ``[camera]``
(``common/vehicles/<name>.toml``, :class:`common.vehicle.Camera`; no geometry in this
module): image size, horizontal field of view (``fx = fy = (width / 2) / tan(hfov / 2)``),
the left camera's position (``forward_m``, ``left_m``, ``height_m`` above the water) and
the baseline to the right camera (to starboard), both looking along the bow, level (the
boat is planar; a pitched camera is refused). For the Heron (``heron``, ``heron-sim``):
640 x 360, 110 deg (224 px), 0.5 m up, 0.2 m forward, 0.12 m baseline. Optical frame x
right, y down, z forward; depth is z (metres) aligned to the left image.
:class:`CameraConfig` (the sim config's ``[camera]``) holds the depth model and the JPEG
quality; :class:`CameraRig` is both, resolved.

Rendering is per column, then broadcast over rows (no Python loop per pixel):

1. **Rays**: each column's horizontal ray is sphere-traced through the distance-to-land
   field of the world's 1 m grid (about 20 vectorised steps for all columns) to the shore;
   above-water rocks and logs are intersected analytically.
2. **Shore** as a vertical surface at the hit's forward depth ``Z``: a reed/bank band
   (0.4-1.6 m) then trees (height varying along the shore around ``tree_height_m``), both
   textured in *world* coordinates (the hit point's bearing from the lake's centre and its
   height), so both cameras see the same texture and stereo matching works on it.
3. **Sky**: a panorama (gradient, sun halo, clouds) indexed by azimuth and elevation.
4. **Water** below each column's waterline row ``r_w = cy + fy h / Z``: the mirror image
   of the direct scene is the direct image flipped about ``r_w`` (a point at height ``z``
   and depth ``Z`` appears at ``cy - fy (z - h)/Z`` and its reflection at
   ``cy + fy (z + h)/Z``); ripples displace the mirrored row with a noise field in world
   coordinates (stronger near the boat); Fresnel-weighted blend with the water's own
   colour; sun glare along the sun's azimuth; distance haze on the shore.
5. **Exposure** per scenario (``[camera]``: sun, exposure, ripple, haze, tree height).

Depth imitates a stereo camera on water: NaN on sky and on calm, texture-less water;
the water plane's depth ``Z = fy h / (r - cy)`` on rippled patches; the *reflection's*
depth (the mirrored shore's ``Z``) where a calm patch mirrors textured shore; Gaussian
noise with ``sigma_Z = Z^2 sigma_d / (fx B)`` (``sigma_d`` = 0.1 px, sub-pixel matching);
NaN beyond 35 m.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from common import vehicle
from common.messages import intrinsics_of
from sim.boat import sim_vehicle
from sim.scenario import CameraSection, Scenario
from sim.world import World

# Texture resolutions (texels per metre) of the shore texture.
TEX_U_PER_M = 4.0
TEX_V_PER_M = 10.0
TEX_W = 4096
TEX_H = 256  # 25.6 m of height
SKY_W = 1440  # 0.25 deg per texel of azimuth
SKY_H = 400  # elevation -10 .. 90 deg at 0.25 deg
RIPPLE_N = 512
RIPPLE_M = 0.15  # metres per ripple texel


@dataclass
class CameraConfig:
    """The simulated camera's depth model and encoding (the sim config's ``[camera]``); its
    geometry is the vehicle description's (module docstring)."""

    max_depth_m: float = 35.0
    """Depth beyond this (m) is NaN, as a stereo camera's range."""
    disparity_sigma_px: float = 0.1
    """Stereo matching noise (px): depth sigma = Z^2 sigma / (fx B)."""
    max_range_m: float = 3000.0
    """Rays are traced this far (m)."""
    jpeg_quality: int = 85


@dataclass(frozen=True)
class CameraRig:
    """What the renderer uses: the description's camera geometry and the model settings."""

    width: int
    height: int
    hfov_deg: float
    fx: float
    """Focal lengths and principal point (pixels), from :class:`common.vehicle.Camera`."""
    fy: float
    cx: float
    cy: float
    height_m: float
    """Left camera above the water (m)."""
    forward_m: float
    """Left camera ahead of the boat origin (FLU x, m)."""
    left_m: float
    """Left camera left of the boat origin (FLU y, m)."""
    baseline_m: float
    """The right camera is this far (m) to starboard of the left one."""
    max_depth_m: float
    disparity_sigma_px: float
    max_range_m: float
    jpeg_quality: int

    @classmethod
    def of(cls, cam: vehicle.Camera, model: CameraConfig | None = None) -> CameraRig:
        """The rig of a description's camera with a depth model (default settings if None);
        ValueError for a pitched camera (the renderer's columns are vertical)."""
        if cam.pitch_deg != 0.0:
            raise ValueError(
                f"camera pitch_deg {cam.pitch_deg} is not supported by the simulator "
                "(it renders a level camera)"
            )
        m = model or CameraConfig()
        return cls(
            width=cam.width,
            height=cam.height,
            hfov_deg=cam.hfov_deg,
            fx=cam.fx,
            fy=cam.fy,
            cx=cam.cx,
            cy=cam.cy,
            height_m=cam.height_m,
            forward_m=cam.forward_m,
            left_m=cam.left_m,
            baseline_m=cam.baseline_m,
            max_depth_m=m.max_depth_m,
            disparity_sigma_px=m.disparity_sigma_px,
            max_range_m=m.max_range_m,
            jpeg_quality=m.jpeg_quality,
        )

    def intrinsics(self) -> dict[str, float | int]:
        """The intrinsics fields of a ``CameraImage`` message (pixels; baseline m)."""
        return intrinsics_of(self)


@dataclass
class Frame:
    """One rendered stereo frame: BGR uint8 images, depth float32 (m, NaN = none), mask."""

    left: np.ndarray
    right: np.ndarray | None  # None: not rendered (render(right=False))
    depth: np.ndarray
    water: np.ndarray  # bool, true water pixels of the left image
    info: dict = field(default_factory=dict)


def _noise(rng: np.random.Generator, shape: tuple[int, ...], sigma, wrap: bool = True):
    n = ndimage.gaussian_filter(
        rng.standard_normal(shape), sigma, mode="wrap" if wrap else "reflect"
    )
    return (n - n.mean()) / (n.std() + 1e-12)


def _fbm(rng: np.random.Generator, shape: tuple[int, int], sigmas: tuple) -> np.ndarray:
    out = np.zeros(shape)
    for k, s in enumerate(sigmas):
        out += _noise(rng, shape, s) * 0.6**k
    return (out - out.mean()) / out.std()


def _wrap(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` modulo ``n`` in place (float32; OpenCV's BORDER_WRAP only wraps one period)."""
    a -= np.floor(a * np.float32(1.0 / n)) * np.float32(n)
    return a


class Textures:
    """Procedural textures (seeded): shore (reeds + trees, BGR), sky panorama, ripples."""

    def __init__(self, cam: CameraSection) -> None:
        rng = np.random.default_rng(cam.seed)
        # 1-D profiles along the shore: reed height and tree height (metres).
        prof = _noise(rng, (TEX_W,), 30.0)
        prof2 = _noise(rng, (TEX_W,), 6.0)
        self.reed_h = np.clip(1.3 + 0.45 * prof2 + 0.3 * prof, 0.3, 2.6).astype(np.float32)
        gaps = _noise(rng, (TEX_W,), 60.0)
        tree = cam.tree_height_m * (1.0 + 0.35 * prof + 0.12 * _noise(rng, (TEX_W,), 3.0))
        # Clearings (grass only) fade in over a few metres rather than as a cliff.
        keep = np.clip((gaps + 1.2) / 0.35, 0.0, 1.0)
        tree = self.reed_h + 0.5 + (tree - self.reed_h - 0.5) * keep
        self.tree_h = np.clip(tree, self.reed_h + 0.3, TEX_H / TEX_V_PER_M - 0.5).astype(np.float32)
        self.shore = self._shore_texture(rng)
        self.sky = self._sky(rng, cam)
        self.ripple = _fbm(rng, (RIPPLE_N, RIPPLE_N), ((0.6, 1.5), (1.5, 4.0), (4.0, 10.0))).astype(
            np.float32
        )
        calm = _noise(rng, (RIPPLE_N // 8, RIPPLE_N // 8), 3.0)  # 1.2 m texels
        self.textured = (calm > 0.2 - 0.8 * cam.ripple).astype(np.float32)

    def _shore_texture(self, rng: np.random.Generator) -> np.ndarray:
        v = np.arange(TEX_H)[:, None] / TEX_V_PER_M  # height, m (row 0 = waterline)
        leaf = _fbm(rng, (TEX_H, TEX_W), (0.8, 2.0, 5.0, 12.0))
        clump = _noise(rng, (TEX_H, TEX_W), (25.0, 18.0))  # crowns: light and dark masses
        streak = _noise(rng, (TEX_H, TEX_W), (8.0, 0.6))  # reed stems: vertical
        species = _noise(rng, (1, TEX_W), (1.0, 80.0))  # hue drifts along the shore
        # Trees (BGR): greens from olive to blue-green, sunlit crowns and deep shade.
        g = 0.36 + 0.08 * species + 0.07 * leaf + 0.10 * clump
        species = np.broadcast_to(species, g.shape)
        tree = np.stack([0.17 + 0.05 * species - 0.03 * clump, g, 0.27 + 0.07 * species], -1)
        tree *= np.clip(0.62 + 0.22 * leaf + 0.22 * clump, 0.2, 1.1)[..., None]
        # Reeds / bank: straw-olive stems, darker towards the water.
        reed = np.stack([0.30 + 0.04 * streak, 0.48 + 0.07 * streak, 0.50 + 0.08 * streak], -1)
        reed *= (0.65 + 0.25 * np.clip(v / 1.5, 0, 1) + 0.1 * leaf)[..., None]
        tex = np.where((v < self.reed_h[None, :])[..., None], reed, tree)
        return np.clip(tex * 255, 0, 255).astype(np.uint8)

    def _sky(self, rng: np.random.Generator, cam: CameraSection) -> np.ndarray:
        elev = np.radians(90.0 - np.arange(SKY_H) * 0.25)[:, None]  # row 0 = zenith
        az = np.radians(np.arange(SKY_W) * 0.25)[None, :]  # compass
        t = np.clip(np.sin(np.maximum(elev, 0.0)), 0, 1) ** 0.6
        horizon = np.array([0.92, 0.85, 0.76])  # BGR pale blue-white
        zenith = np.array([0.86, 0.62, 0.36])
        sky = horizon * (1 - t[..., None]) + zenith * t[..., None]
        sky = np.broadcast_to(sky, (SKY_H, SKY_W, 3)).copy()
        sun_az, sun_el = math.radians(cam.sun_azimuth_deg), math.radians(cam.sun_elevation_deg)
        cosang = np.sin(elev) * math.sin(sun_el) + np.cos(elev) * math.cos(sun_el) * np.cos(
            az - sun_az
        )
        sky += 0.18 * (np.clip(cosang, 0, 1) ** 16)[..., None]
        clouds = _fbm(rng, (SKY_H, SKY_W), ((6.0, 18.0), (16.0, 50.0), (40.0, 120.0)))
        c = np.clip((clouds - 0.3) / 1.8, 0, 1) ** 1.5
        c = (c * np.clip(np.sin(np.maximum(elev, 0.0)) * 6, 0, 1))[..., None]
        sky = sky * (1 - 0.6 * c) + 0.95 * 0.6 * c
        return np.clip(sky * 255, 0, 255).astype(np.uint8)


class StereoCamera:
    """Renders :class:`Frame` objects of a :class:`~sim.world.World` from boat poses."""

    def __init__(
        self,
        world: World,
        cfg: CameraConfig | None = None,
        camera: vehicle.Camera | None = None,
    ) -> None:
        """``camera``: the geometry (a vehicle description's ``[camera]``); None = that of
        the description the simulator runs (``sim.boat.sim_vehicle()``: the environment's
        ``ASV_VEHICLE_DESCRIPTION``, else ``heron-sim``)."""
        self.world = world
        self.cfg = CameraRig.of(camera if camera is not None else sim_vehicle().camera, cfg)
        self.look: CameraSection = world.scenario.camera
        self.tex = Textures(self.look)
        g = world.grid
        self.dist_land = (ndimage.distance_transform_edt(g.water) * g.res).astype(np.float32)
        ys, xs = np.nonzero(g.water)
        self.centre = (float(xs.mean() * g.res + g.x0), float(ys.mean() * g.res + g.y0))
        c = self.cfg
        cols = np.arange(c.width, dtype=np.float64)
        self.a = np.arctan((cols - c.cx) / c.fx)  # column angle, rad (right positive)
        self.cos_a = np.cos(self.a)
        self.inv_cos = (1.0 / self.cos_a).astype(np.float32)
        rows = np.arange(c.height, dtype=np.float64)[:, None]
        self.rows = rows
        self.rows_f = rows.astype(np.float32)
        self.cols_f = np.ascontiguousarray(
            np.broadcast_to(np.arange(c.width, dtype=np.float32)[None, :], (c.height, c.width))
        )
        dr = rows - c.cy
        # Fresnel-like weight of the reflection (Schlick, then softened: wavy water).
        depress = np.arctan2(np.maximum(dr, 1e-3), c.fy)
        schlick = 0.02 + 0.98 * (1 - np.sin(depress)) ** 5
        self.fresnel = (0.45 + 0.53 * schlick).astype(np.float32)
        self.z_plane = np.where(dr > 0.5, c.fy * c.height_m / np.maximum(dr, 0.5), 1e6).astype(
            np.float32
        )  # (H, 1) forward depth of the water plane per row, m
        elev = np.arctan2(-dr, np.hypot(c.fx, cols - c.cx)[None, :])  # (H, W) rad
        self.sky_y = ((90.0 - np.degrees(np.abs(elev))) * 4.0).astype(np.float32)
        self.ripple_amp = (
            2.5 * self.look.ripple * np.clip(6.0 / np.maximum(self.z_plane, 1.0), 0.15, 3.0)
        ).astype(np.float32)
        base = np.array([40, 58, 38], np.uint8)  # BGR: dark green-brown lake water
        self.water_base = np.broadcast_to(base, (c.height, c.width, 3)).copy()
        self.textured_range = np.float32(12.0 * (0.5 + self.look.ripple))
        self.rng = np.random.default_rng(self.look.seed + 1)
        self.noise = self.rng.standard_normal((2 * c.height, 2 * c.width)).astype(np.float32)
        self.sun_enu = math.radians(90.0 - self.look.sun_azimuth_deg)
        self.sun_k = math.sin(math.radians(max(self.look.sun_elevation_deg, 5.0)))
        self.exposure = self.look.exposure

    # ------------------------------------------------------------------ rays

    def _march(self, px: float, py: float, phi: np.ndarray):
        """Horizontal distance (m) from (px, py) along bearings ``phi`` (ENU) to land.

        Sphere tracing on the distance-to-land field (steps of at least 0.75 m), then five
        bisections between the last water point and the first land point (~3 cm)."""
        g = self.world.grid
        c, s = np.cos(phi), np.sin(phi)
        t = np.zeros_like(phi)
        last = np.zeros_like(phi)  # last position known to be in water
        alive = np.ones(phi.shape, bool)
        h, w = g.water.shape

        def field(tt: np.ndarray) -> np.ndarray:
            col = ((px + tt * c - g.x0) / g.res).astype(np.int64)
            row = ((py + tt * s - g.y0) / g.res).astype(np.int64)
            inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
            return np.where(
                inside, self.dist_land[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], -1.0
            )

        for _ in range(48):
            f = field(t)
            hit = f <= 0.0
            alive &= ~hit & (t < self.cfg.max_range_m)
            if not alive.any():
                break
            last = np.where(alive, t, last)
            t = np.where(alive, t + np.maximum(f - 1.5 * g.res, 0.75), t)  # never past land
        lo, hi = last, t
        for _ in range(5):
            mid = 0.5 * (lo + hi)
            wet = field(mid) > 0.0
            lo, hi = np.where(wet, mid, lo), np.where(wet, hi, mid)
        t = np.where(alive, t, hi)
        d = np.where(alive | (t >= self.cfg.max_range_m), np.inf, t)
        return d, px + t * c, py + t * s

    def _obstacles(self, px: float, py: float, phi: np.ndarray):
        """Nearest above-water obstacle per column: (distance m or inf, top height m)."""
        dist = np.full(phi.shape, np.inf)
        top = np.zeros(phi.shape)
        c, s = np.cos(phi), np.sin(phi)
        for rk in self.world.rocks:
            if rk.top <= 0:
                continue
            ox, oy = rk.x - px, rk.y - py
            b = ox * c + oy * s
            disc = b * b - (ox * ox + oy * oy - rk.radius**2)
            t = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
            t = np.where(t > 0.05, t, np.inf)
            nearer = t < dist
            dist, top = np.where(nearer, t, dist), np.where(nearer, rk.top, top)
        for lg in self.world.logs:
            # A log is a short, low segment: intersect the ray with its segment.
            ex, ey = lg.x1 - lg.x0, lg.y1 - lg.y0
            den = c * ey - s * ex
            with np.errstate(divide="ignore", invalid="ignore"):
                t = ((lg.x0 - px) * ey - (lg.y0 - py) * ex) / den
                u = ((lg.x0 - px) * s - (lg.y0 - py) * c) / den
            ok = (np.abs(den) > 1e-9) & (t > 0.05) & (u >= 0) & (u <= 1)
            t = np.where(ok, t, np.inf)
            nearer = t < dist
            dist, top = np.where(nearer, t, dist), np.where(nearer, 2 * lg.radius, top)
        return dist, top

    # ------------------------------------------------------------------ one view

    def _view(self, px: float, py: float, yaw: float, with_depth: bool):
        """Render one camera; returns (BGR uint8, water mask, depth or None).

        Work is per column where possible; per-pixel work is in float32 on the water rows
        only, or in uint8 through OpenCV."""
        cfg, tex, look = self.cfg, self.tex, self.look
        H, W, h = cfg.height, cfg.width, cfg.height_m
        phi = yaw - self.a
        d, hx, hy = self._march(px, py, phi)
        Z = d * self.cos_a  # forward depth of the shore, m (inf: none)
        finite = np.isfinite(Z)
        Zs = np.where(finite, Z, 1e6).astype(np.float32)
        r_w = (cfg.cy + cfg.fy * h / Zs).astype(np.float32)  # waterline row per column
        u = np.arctan2(hy - self.centre[1], hx - self.centre[0]) * (1500.0 * TEX_U_PER_M)
        u = np.mod(u, TEX_W).astype(np.float32)
        ui = u.astype(np.int64) % TEX_W
        tree_h = np.where(finite, tex.tree_h[ui], 0.0)
        r_top = (cfg.cy - cfg.fy * (tree_h - h) / Zs).astype(np.float32)  # tree tops' row
        rows = self.rows_f
        water = rows >= r_w[None, :]
        shore = ~water & (rows >= r_top[None, :])
        # Direct image (rows above the lowest waterline only: all reflections come from
        # there): sky panorama, shore texture (height → texture row) over it.
        rmax = min(H, int(math.ceil(float(r_w.max()))) + 2)
        top = slice(0, rmax)
        az = (np.mod(90.0 - np.degrees(phi), 360.0) * (SKY_W / 360.0)).astype(np.float32)
        direct = np.empty((H, W, 3), np.uint8)
        direct[top] = cv2.remap(
            tex.sky,
            np.ascontiguousarray(np.broadcast_to(az[None, :], (rmax, W))),
            self.sky_y[top],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_WRAP,
        )
        if finite.any():
            rt = max(0, int(math.floor(float(r_top[finite].min()))))
            band = slice(rt, rmax)
            slope = (Zs / cfg.fy * TEX_V_PER_M).astype(np.float32)  # texture rows per row
            map_y = h * TEX_V_PER_M - (rows[band] - np.float32(cfg.cy)) * slope[None, :]
            np.clip(map_y, 0, TEX_H - 1, out=map_y)
            shore_img = cv2.remap(
                tex.shore,
                np.ascontiguousarray(np.broadcast_to(u[None, :], map_y.shape)),
                map_y,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_WRAP,
            )
            # Distance haze: blend each column towards the horizon colour (integer weights).
            haze = 1.0 - np.exp(-np.where(finite, d, 0.0) / (4000.0 * (1.05 - look.haze)))
            if haze.max() > 0.02:
                hz = np.ascontiguousarray(
                    np.broadcast_to(direct[max(int(cfg.cy) - 3, 0)][None], shore_img.shape)
                )
                wh = np.ascontiguousarray(
                    np.broadcast_to(haze.astype(np.float32)[None, :], map_y.shape)
                )
                shore_img = cv2.blendLinear(shore_img, hz, 1 - wh, wh)
            cv2.copyTo(shore_img, shore[band].view(np.uint8), direct[band])
        # Water rows (below the highest waterline): mirrored, rippled, blended.
        r0 = int(max(0, math.floor(float(r_w.min()))))
        img = direct
        sub = slice(r0, H)
        zp = self.z_plane[sub]  # (h', 1) forward depth of the water plane per row
        # Water points in ripple texels, world-fixed: the camera's position modulo the
        # texture plus the local offset (kept < 2 km so OpenCV's fixed-point maps hold it).
        dist_w = np.minimum(zp, np.float32(2000.0)) * self.inv_cos[None, :]  # horizontal m
        kx = (np.cos(phi) / RIPPLE_M).astype(np.float32)[None, :]
        ky = (np.sin(phi) / RIPPLE_M).astype(np.float32)[None, :]
        ox, oy = (px / RIPPLE_M) % RIPPLE_N, (py / RIPPLE_M) % RIPPLE_N
        rx = _wrap(dist_w * kx + np.float32(ox), RIPPLE_N)
        ry = _wrap(dist_w * ky + np.float32(oy), RIPPLE_N)
        rip = cv2.remap(tex.ripple, rx, ry, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        amp = self.ripple_amp[sub]
        mirror_y = 2 * r_w[None, :] - rows[sub] + amp * rip
        np.clip(mirror_y, 0, rmax - 1, out=mirror_y)
        refl = cv2.remap(
            direct[top],
            self.cols_f[sub],
            mirror_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        refl = cv2.convertScaleAbs(refl, alpha=0.8)  # water absorbs: reflections darker
        wgt = self.fresnel[sub] + np.float32(0.08 * look.ripple) * rip
        np.clip(wgt, 0, 1, out=wgt)
        shade = cv2.convertScaleAbs(rip, alpha=10.0 * look.ripple, beta=0)  # 0..~25
        waterc = cv2.add(self.water_base[sub], cv2.cvtColor(shade, cv2.COLOR_GRAY2BGR))
        blended = cv2.blendLinear(refl, waterc, wgt, 1 - wgt)
        gw = self.glare_w(phi)
        glare_cols = np.flatnonzero(gw > 0.02)
        if len(glare_cols):
            sparkle = np.clip(rip[:, glare_cols] - 0.9, 0, None) * np.float32(90.0 * self.sun_k)
            g = sparkle * gw[glare_cols].astype(np.float32)[None, :]
            gl = blended[:, glare_cols].astype(np.float32) + g[..., None]
            blended[:, glare_cols] = np.clip(gl, 0, 255).astype(np.uint8)
        cv2.copyTo(blended, water[sub].view(np.uint8), img[sub])
        # Above-water obstacles drawn over (rocks grey-brown, logs dark brown).
        od, otop = self._obstacles(px, py, phi)
        oZ = (od * self.cos_a).astype(np.float32)
        obst = None
        if np.isfinite(oZ).any():
            oZs = np.where(np.isfinite(oZ) & (oZ < Zs), oZ, np.float32(1e6))
            o_bot = cfg.cy + cfg.fy * h / oZs
            o_top = cfg.cy - cfg.fy * (otop - h) / oZs
            obst = (rows >= o_top[None, :]) & (rows <= o_bot[None, :])
            img[obst] = (70, 85, 95)
            water = water & ~obst
        if self.exposure != 1.0:
            img = cv2.convertScaleAbs(img, alpha=self.exposure)
        depth = None
        if with_depth:
            depth = self._depth(Z, shore, water, obst, oZ, rx, ry, mirror_y, r0)
        return img, water, depth

    def glare_w(self, phi: np.ndarray) -> np.ndarray:
        """Per-column weight of the sun's glitter path on the water (0..1)."""
        dphi = (phi - self.sun_enu + np.pi) % (2 * np.pi) - np.pi
        return np.exp(-((dphi / 0.12) ** 2))

    def _depth(self, Z, shore, water, obst, oZ, rx, ry, mirror_y, r0):
        cfg = self.cfg
        H, W = cfg.height, cfg.width
        depth = np.full((H, W), np.nan, np.float32)
        zrow = np.broadcast_to(Z.astype(np.float32)[None, :], (H, W))
        np.copyto(depth, zrow, where=shore)
        sub = slice(r0, H)
        textured = (
            cv2.remap(
                self.tex.textured,
                rx * np.float32(1 / 8),  # 8x coarser: calm and rippled patches of ~1 m
                ry * np.float32(1 / 8),
                cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_WRAP,
            )
            > 0.5
        )
        wsub = water[sub]
        plane = wsub & textured & (self.z_plane[sub] < self.textured_range)
        dsub = depth[sub]
        np.copyto(dsub, np.broadcast_to(self.z_plane[sub], plane.shape), where=plane)
        # Calm water mirroring textured shore: the reflection's (virtual image's) depth.
        my = np.clip(mirror_y, 0, H - 1).astype(np.int64)
        mirrored_shore = np.take_along_axis(shore, my, axis=0)
        refl = wsub & ~plane & mirrored_shore
        np.copyto(dsub, zrow[sub], where=refl)
        if obst is not None:
            np.copyto(depth, np.broadcast_to(oZ[None, :], (H, W)), where=obst)
        # Stereo noise sigma_Z = Z^2 sigma_d / (f B), from a pre-drawn table (random window).
        oy = int(self.rng.integers(0, H))
        ox = int(self.rng.integers(0, W))
        n = self.noise[oy : oy + H, ox : ox + W]
        k = np.float32(cfg.disparity_sigma_px / (cfg.fx * cfg.baseline_m))
        np.copyto(depth, np.float32(np.nan), where=~(depth <= cfg.max_depth_m))  # out of range
        depth += depth * depth * k * n
        bad = ~(depth <= cfg.max_depth_m)  # NaN too
        bad |= depth <= 0
        np.copyto(depth, np.float32(np.nan), where=bad)
        return depth

    # ------------------------------------------------------------------ frames

    def eye(self, x: float, y: float, yaw: float, right: bool) -> tuple[float, float]:
        """World (x, y) of the left or right camera for a boat pose."""
        f = self.cfg.forward_m
        side = self.cfg.left_m - (self.cfg.baseline_m if right else 0.0)  # right: starboard
        c, s = math.cos(yaw), math.sin(yaw)
        return x + f * c - side * s, y + f * s + side * c

    def render(self, x: float, y: float, yaw: float, right: bool = True) -> Frame:
        """The stereo frame seen from boat pose (x, y, yaw) (ENU m, rad); ``right`` False
        renders the left view and the depth only (``Frame.right`` None: about 40 % of the
        frame's time saved when nothing takes the right image)."""
        lx, ly = self.eye(x, y, yaw, right=False)
        left, water, depth = self._view(lx, ly, yaw, with_depth=True)
        img = None
        if right:
            rx, ry = self.eye(x, y, yaw, right=True)
            img, _, _ = self._view(rx, ry, yaw, with_depth=False)
        return Frame(left, img, depth, water, {"pose": (x, y, yaw)})

    def encode(self, img: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.cfg.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()


def poses_along_edges(world: World, n: int, seed: int = 0) -> list[tuple[float, float, float]]:
    """``n`` boat poses on the graph's edge paths (random points, heading along the path with
    a random deviation of up to 60 deg), a camera's-eye tour of the lake."""
    rng = np.random.default_rng(seed)
    g = world.graph
    lines = [np.asarray(e.path, float) for e in (*g.edges, *g.stochastic_edges) if e.path]
    out = []
    while len(out) < n:
        line = lines[int(rng.integers(len(lines)))]
        seg = int(rng.integers(len(line) - 1))
        a, b = line[seg], line[seg + 1]
        p = a + rng.uniform() * (b - a)
        yaw = math.atan2(b[1] - a[1], b[0] - a[0]) + rng.uniform(-1.0, 1.0)
        yaw += math.pi if rng.uniform() < 0.5 else 0.0
        if world.is_water(p[0], p[1]) and not world.solid(p[0], p[1], 0.3):
            out.append((float(p[0]), float(p[1]), float(math.remainder(yaw, 2 * math.pi))))
    return out


def poses_near_shore(
    world: World, n: int, seed: int = 0, dist_m: tuple[float, float] = (8.0, 60.0)
) -> list[tuple[float, float, float]]:
    """``n`` poses ``dist_m`` from the shore, facing it within +-50 deg (where the boat
    works when it samples near the bank, and what the real training frames show)."""
    rng = np.random.default_rng(seed)
    gr = world.grid
    dist = ndimage.distance_transform_edt(gr.water) * gr.res
    cand = np.argwhere((dist >= dist_m[0]) & (dist <= dist_m[1]))
    gy, gx = np.gradient(dist)
    out = []
    while len(out) < n:
        r, c = cand[int(rng.integers(len(cand)))]
        x, y = gr.x0 + (c + 0.5) * gr.res, gr.y0 + (r + 0.5) * gr.res
        if world.solid(x, y, 0.3):
            continue
        to_shore = math.atan2(-gy[r, c], -gx[r, c])
        yaw = math.remainder(to_shore + rng.uniform(-0.9, 0.9), 2 * math.pi)
        out.append((float(x), float(y), float(yaw)))
    return out


def render_dataset(
    scenario: Scenario | None = None, n: int = 40, seed: int = 0
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``n`` (left BGR, water mask) pairs from poses along the example lake (or ``scenario``)."""
    from sim.scenario import load_scenario
    from sim.world import build_world

    world = build_world(scenario or load_scenario())
    cam = StereoCamera(world)
    far = n // 4  # three quarters near the shore, like the real frames
    poses = poses_near_shore(world, n - far, seed) + poses_along_edges(world, far, seed)
    for x, y, yaw in poses:
        f = cam.render(x, y, yaw)
        yield f.left, f.water
