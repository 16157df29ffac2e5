"""The 2D top-down "game-style" view, drawn with OpenCV, headless, any size to 3840x2160.

The static scene (backdrop, table, grid, walls, obstacles, legend, scale bar, HUD panel)
is drawn once per renderer into a background image; each frame copies it and draws
only what moves: trails, waypoints, goals, IR rays shaded by reading, robots with their
heading, and the step/time text. Coordinates go through OpenCV's fixed-point ``shift``
so anti-aliased shapes sit at sub-pixel positions.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from khsim.body import BODY_HEIGHT_MM, BODY_RADIUS_MM, IR_DIRECTION_DEG, IR_POLAR_DEG
from khsim.render.frame import Frame
from khsim.render.palette import robot_color_bgr
from khsim.scenario import Scenario

MAX_WIDTH, MAX_HEIGHT = 3840, 2160
SHIFT = 4  # fixed-point bits for OpenCV drawing
ONE = 1 << SHIFT
AA = cv2.LINE_AA
FONT = cv2.FONT_HERSHEY_DUPLEX
RAY_LENGTH_MM = 60.0
RAY_LEVELS = 6
LEGEND_MAX = 12

BACKDROP = (38, 32, 28)
TABLE = (226, 234, 238)
GRID = (208, 216, 220)
WALL = (70, 62, 56)
OBSTACLE = (92, 84, 78)
OBSTACLE_EDGE = (52, 46, 42)
SHADOW = (180, 188, 192)
TEXT = (245, 245, 245)
PANEL = (20, 18, 16)


def _blend(a: tuple[int, int, int], b: tuple[int, int, int], w: float) -> tuple[int, int, int]:
    return tuple(int(round(x * (1 - w) + y * w)) for x, y in zip(a, b, strict=True))


class TopDownRenderer:
    """Draws :class:`Frame` objects of ``scenario`` into ``width`` x ``height`` BGR images."""

    def __init__(
        self,
        scenario: Scenario,
        width: int = 1280,
        height: int = 720,
        *,
        title: str | None = None,
        show_rays: bool = True,
        show_trails: bool = True,
        show_legend: bool = True,
    ) -> None:
        if not (16 <= width <= MAX_WIDTH and 16 <= height <= MAX_HEIGHT):
            raise ValueError(f"size {width}x{height} outside 16x16..{MAX_WIDTH}x{MAX_HEIGHT}")
        self.scenario = scenario
        self.width, self.height = int(width), int(height)
        self.title = scenario.name if title is None else title
        self.show_rays, self.show_trails, self.show_legend = show_rays, show_trails, show_legend
        self.ui = self.height / 1080.0  # UI scale: 1.0 at 1080p
        self._layout()
        n = len(scenario.robots)
        self.colors = [robot_color_bgr(i) for i in range(n)]
        self.trail_colors = [_blend(c, TABLE, 0.45) for c in self.colors]
        self.rim_colors = [_blend(c, (0, 0, 0), 0.45) for c in self.colors]
        self.ray_colors = [
            _blend((150, 160, 165), (40, 40, 235), k / (RAY_LEVELS - 1)) for k in range(RAY_LEVELS)
        ]
        polar = np.radians(IR_POLAR_DEG)
        direction = np.radians(IR_DIRECTION_DEG)
        self._ray_polar, self._ray_dir = polar, direction
        self.background = self._draw_background()
        self._canvas = np.empty_like(self.background)
        # Trails only grow: they are drawn incrementally onto a cached copy of the background.
        self._trail_layer = self.background.copy()
        self._trail_drawn = np.zeros(n, dtype=np.int64)
        self._trail_first = np.full((n, 2), np.nan)

    # ---------------------------------------------------------------- geometry

    def _layout(self) -> None:
        margin = max(8, int(0.03 * min(self.width, self.height)))
        top = int(56 * self.ui) + margin  # room for the HUD line above the table
        sc = self.scenario
        avail_w, avail_h = self.width - 2 * margin, self.height - top - margin
        self.scale = min(avail_w / sc.width, avail_h / sc.height)  # px per mm
        table_w, table_h = sc.width * self.scale, sc.height * self.scale
        self.origin_x = (self.width - table_w) / 2
        self.origin_y = top + (avail_h - table_h) / 2 + table_h  # pixel y of world y = 0
        self.margin, self.top = margin, top

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """World mm (..., 2) to float pixel coordinates (..., 2)."""
        xy = np.asarray(xy, dtype=float)
        out = np.empty_like(xy)
        out[..., 0] = self.origin_x + xy[..., 0] * self.scale
        out[..., 1] = self.origin_y - xy[..., 1] * self.scale
        return out

    def _fx(self, xy: np.ndarray) -> np.ndarray:
        """World mm to OpenCV fixed-point int32 pixel coordinates."""
        return np.round(self.to_px(xy) * ONE).astype(np.int32)

    def _px(self, mm: float) -> int:
        """A length in mm to fixed-point pixels."""
        return max(1, int(round(mm * self.scale * ONE)))

    def _thick(self, px: float) -> int:
        return max(1, int(round(px * self.ui)))

    # ---------------------------------------------------------------- static scene

    def _draw_background(self) -> np.ndarray:
        img = np.empty((self.height, self.width, 3), np.uint8)
        img[:] = BACKDROP
        sc = self.scenario
        corners = self._fx(np.array([[0, 0], [sc.width, 0], [sc.width, sc.height], [0, sc.height]]))
        wall = self._px(12.0)
        cv2.fillPoly(img, [corners], TABLE, AA, SHIFT)
        if sc.objects:  # a table with things to carry: its lamps mark where they go
            self._draw_lamp_glow(img, corners)
        self._draw_grid(img)
        for obstacle in sc.obstacles:
            poly = np.asarray(obstacle.polygon, dtype=float)
            shadow = self._fx(poly + np.array([6.0, -6.0]))
            cv2.fillPoly(img, [shadow], SHADOW, AA, SHIFT)
        for obstacle in sc.obstacles:
            pts = self._fx(np.asarray(obstacle.polygon, dtype=float))
            cv2.fillPoly(img, [pts], OBSTACLE, AA, SHIFT)
            cv2.polylines(img, [pts], True, OBSTACLE_EDGE, self._thick(2), AA, SHIFT)
        cv2.polylines(img, [corners], True, WALL, max(1, wall // ONE), AA, SHIFT)
        if sc.objects:
            self._draw_lamps(img)
        self._draw_hud_panel(img)
        if self.show_legend:
            self._draw_legend(img)
        self._draw_scale_bar(img)
        return img

    def _draw_lamp_glow(self, img: np.ndarray, corners: np.ndarray) -> None:
        """A warm glow 200 mm round each lamp (the foraging nest's radius), on the table."""
        glow = img.copy()
        for light in self.scenario.lights:
            c = self._fx(np.asarray(light.position, dtype=float))
            cv2.circle(glow, (int(c[0]), int(c[1])), self._px(200.0), LAMP_GLOW, -1, AA, SHIFT)
        table = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(table, [corners], 255, cv2.LINE_8, SHIFT)
        inside = table > 0
        img[inside] = (0.35 * glow[inside] + 0.65 * img[inside]).astype(np.uint8)

    def _draw_lamps(self, img: np.ndarray) -> None:
        """Each lamp's bright core."""
        for light in self.scenario.lights:
            c = self._fx(np.asarray(light.position, dtype=float))
            centre = (int(c[0]), int(c[1]))
            cv2.circle(img, centre, self._px(14.0), LAMP_CORE, -1, AA, SHIFT)
            cv2.circle(img, centre, self._px(14.0), OBSTACLE_EDGE, self._thick(1), AA, SHIFT)

    def _draw_grid(self, img: np.ndarray) -> None:
        sc = self.scenario
        step = 100.0 if max(sc.width, sc.height) <= 4000 else 500.0
        if step * self.scale < 6:
            return
        lines = []
        for x in np.arange(step, sc.width, step):
            lines.append(self._fx(np.array([[x, 0], [x, sc.height]])))
        for y in np.arange(step, sc.height, step):
            lines.append(self._fx(np.array([[0, y], [sc.width, y]])))
        if lines:
            cv2.polylines(img, lines, False, GRID, 1, AA, SHIFT)

    def _text(self, img, text, org, scale, color=TEXT, thickness=1) -> None:
        cv2.putText(img, text, org, FONT, scale * self.ui, color, self._thick(thickness), AA)

    def _draw_hud_panel(self, img: np.ndarray) -> None:
        x0, y0 = self.margin, int(self.margin * 0.5)
        self._hud_org = (x0, y0 + int(40 * self.ui))
        self._text(
            img, self.title, (self.width - self.margin - self._title_w(), self._hud_org[1]), 1.0
        )

    def _title_w(self) -> int:
        (w, _), _ = cv2.getTextSize(self.title, FONT, 1.0 * self.ui, self._thick(1))
        return w

    def _draw_legend(self, img: np.ndarray) -> None:
        n = len(self.colors)
        shown = min(n, LEGEND_MAX)
        if shown == 0:
            return
        row = int(30 * self.ui)
        box_w = int(150 * self.ui)
        x0 = self.width - self.margin - box_w
        y0 = self.top + int(8 * self.ui)
        rows = shown + (1 if n > shown else 0)
        overlay = img.copy()
        cv2.rectangle(
            overlay, (x0, y0), (x0 + box_w, y0 + rows * row + int(10 * self.ui)), PANEL, -1
        )
        cv2.addWeighted(overlay, 0.6, img, 0.4, 0, dst=img)
        for i in range(shown):
            cy = y0 + int(10 * self.ui) + i * row + row // 2
            cx = x0 + int(20 * self.ui)
            cv2.circle(img, (cx, cy), max(2, int(9 * self.ui)), self.colors[i], -1, AA)
            self._text(img, f"robot {i}", (cx + int(20 * self.ui), cy + int(8 * self.ui)), 0.7)
        if n > shown:
            cy = y0 + int(10 * self.ui) + shown * row + row // 2
            self._text(
                img, f"+{n - shown} more", (x0 + int(12 * self.ui), cy + int(8 * self.ui)), 0.6
            )

    def _draw_scale_bar(self, img: np.ndarray) -> None:
        target_px = 0.15 * self.width
        candidates = (10, 20, 50, 100, 200, 250, 500, 1000, 2000, 5000, 10000)
        length = max((c for c in candidates if c * self.scale <= target_px), default=10)
        x0 = int(self.origin_x)
        y = min(self.height - 6, int(self.origin_y + self.margin * 0.6))
        x1 = x0 + int(round(length * self.scale))
        t = self._thick(3)
        cv2.line(img, (x0, y), (x1, y), TEXT, t, AA)
        for x in (x0, x1):
            cv2.line(img, (x, y - int(6 * self.ui)), (x, y + int(6 * self.ui)), TEXT, t, AA)
        label = f"{length / 10:g} cm" if length < 1000 else f"{length / 1000:g} m"
        self._text(img, label, (x1 + int(10 * self.ui), y + int(7 * self.ui)), 0.6)

    # ---------------------------------------------------------------- per frame

    def render(self, frame: Frame) -> np.ndarray:
        """Draw ``frame``; returns the renderer's own BGR buffer (copy it to keep it)."""
        img = self._canvas
        if self.show_trails:
            self._update_trail_layer(frame)
            np.copyto(img, self._trail_layer)
        else:
            np.copyto(img, self.background)
        self._draw_goals(img, frame)
        self._draw_waypoints(img, frame)
        if self.show_rays and frame.proximity is not None:
            self._draw_rays(img, frame)
        if frame.objects is not None:
            self._draw_objects(img, frame, lifted=False)
        self._draw_robots(img, frame)
        if frame.objects is not None:
            self._draw_objects(img, frame, lifted=True)
        self._draw_hud(img, frame)
        return img

    def _draw_objects(self, img: np.ndarray, frame: Frame, lifted: bool) -> None:
        """Movable objects in their grey levels (outlined); those held above a robot's
        top (``lifted``) are drawn over the robots."""
        assert frame.objects is not None
        rim = self._thick(1)
        for o, (x, y, z, yaw) in zip(self.scenario.objects, frame.objects.tolist(), strict=False):
            if (z - 0.5 * o.height > BODY_HEIGHT_MM) != lifted:
                continue
            g = int(o.grey)
            fill, edge = (g, g, g), (30, 30, 30) if g > 90 else (200, 200, 200)
            if o.shape == "cylinder":
                c = self._fx(np.array([x, y]))
                r = self._px(o.size[0])
                cv2.circle(img, (int(c[0]), int(c[1])), r, fill, -1, AA, SHIFT)
                cv2.circle(img, (int(c[0]), int(c[1])), r, edge, rim, AA, SHIFT)
            else:
                hx, hy = 0.5 * o.size[0], 0.5 * o.size[1]
                cs, sn = math.cos(yaw), math.sin(yaw)
                corners = np.array(
                    [(x + cs * a - sn * b, y + sn * a + cs * b)
                     for a, b in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]
                )  # fmt: skip
                pts = self._fx(corners).reshape(-1, 1, 2)
                cv2.fillPoly(img, [pts], fill, AA, SHIFT)
                cv2.polylines(img, [pts], True, edge, rim, AA, SHIFT)

    def _update_trail_layer(self, frame: Frame) -> None:
        """Draw the trail points added since the last frame; restart if trails shrank or
        belong to another run (a new first point)."""
        trails = frame.trails
        lengths = np.array([len(t) for t in trails], dtype=np.int64)
        firsts = np.array([t[0] if len(t) else (np.nan, np.nan) for t in trails]).reshape(-1, 2)
        stale = (lengths < self._trail_drawn[: len(trails)]).any() or not np.array_equal(
            firsts[self._trail_drawn[: len(trails)] > 0],
            self._trail_first[: len(trails)][self._trail_drawn[: len(trails)] > 0],
        )
        if stale:
            np.copyto(self._trail_layer, self.background)
            self._trail_drawn[:] = 0
        t = self._thick(2.5)
        for i, trail in enumerate(trails):
            start = max(int(self._trail_drawn[i]) - 1, 0)
            if len(trail) - start >= 2:
                pts = self._fx(trail[start:])
                cv2.polylines(self._trail_layer, [pts], False, self.trail_colors[i], t, AA, SHIFT)
            self._trail_drawn[i] = len(trail)
            if len(trail):
                self._trail_first[i] = trail[0]

    def _draw_goals(self, img: np.ndarray, frame: Frame) -> None:
        r = self._px(22.0)
        t = self._thick(3)
        arm = self._px(12.0)
        for i, goal in enumerate(frame.goals):
            if np.isnan(goal[0]):
                continue
            cx, cy = self._fx(goal)
            cv2.circle(img, (int(cx), int(cy)), r, self.colors[i], t, AA, SHIFT)
            cv2.line(
                img,
                (int(cx - arm), int(cy)),
                (int(cx + arm), int(cy)),
                self.colors[i],
                t,
                AA,
                SHIFT,
            )
            cv2.line(
                img,
                (int(cx), int(cy - arm)),
                (int(cx), int(cy + arm)),
                self.colors[i],
                t,
                AA,
                SHIFT,
            )

    def _draw_waypoints(self, img: np.ndarray, frame: Frame) -> None:
        r = self._px(5.0)
        for i, wps in enumerate(frame.waypoints):
            if len(wps) == 0:
                continue
            pts = self._fx(wps)
            if len(pts) >= 2:
                cv2.polylines(img, [pts], False, self.colors[i], 1, AA, SHIFT)
            for x, y in pts:
                cv2.circle(img, (int(x), int(y)), r, self.rim_colors[i], -1, AA, SHIFT)

    def _draw_rays(self, img: np.ndarray, frame: Frame) -> None:
        poses = frame.poses
        h = poses[:, 2:3]
        origin_angle = h + self._ray_polar  # (n, 8)
        ray_angle = h + self._ray_dir
        ox = poses[:, 0:1] + BODY_RADIUS_MM * np.cos(origin_angle)
        oy = poses[:, 1:2] + BODY_RADIUS_MM * np.sin(origin_angle)
        ex = ox + RAY_LENGTH_MM * np.cos(ray_angle)
        ey = oy + RAY_LENGTH_MM * np.sin(ray_angle)
        seg = np.stack([np.stack([ox, oy], -1), np.stack([ex, ey], -1)], axis=2)  # (n,8,2,2)
        seg = self._fx(seg).reshape(-1, 2, 2)
        levels = np.clip(frame.proximity / 1023.0 * RAY_LEVELS, 0, RAY_LEVELS - 1).astype(int)
        levels = levels.reshape(-1)
        t = self._thick(2)
        for k in range(RAY_LEVELS):
            chosen = seg[levels == k]
            if len(chosen):
                cv2.polylines(img, list(chosen), False, self.ray_colors[k], t, AA, SHIFT)

    def _draw_robots(self, img: np.ndarray, frame: Frame) -> None:
        centres = self._fx(frame.poses[:, :2])
        heads = self._fx(
            frame.poses[:, :2]
            + 0.85
            * BODY_RADIUS_MM
            * np.stack([np.cos(frame.poses[:, 2]), np.sin(frame.poses[:, 2])], axis=1)
        )
        r = self._px(BODY_RADIUS_MM)
        rim = self._thick(2)
        head_t = max(1, int(round(BODY_RADIUS_MM * self.scale * 0.18)))
        label = BODY_RADIUS_MM * self.scale >= 12
        for i in range(len(centres)):
            c = (int(centres[i, 0]), int(centres[i, 1]))
            cv2.circle(img, c, r, self.colors[i], -1, AA, SHIFT)
            cv2.circle(img, c, r, self.rim_colors[i], rim, AA, SHIFT)
            cv2.line(
                img, c, (int(heads[i, 0]), int(heads[i, 1])), (255, 255, 255), head_t, AA, SHIFT
            )
            if label:
                self._label(img, str(i), centres[i])

    def _label(self, img: np.ndarray, text: str, centre_fx: np.ndarray) -> None:
        scale = max(0.3, BODY_RADIUS_MM * self.scale / 40.0)
        (w, h), _ = cv2.getTextSize(text, FONT, scale, 1)
        x = int(centre_fx[0] / ONE - w / 2)
        y = int(centre_fx[1] / ONE + BODY_RADIUS_MM * self.scale + h + 4)
        cv2.putText(img, text, (x, y), FONT, scale, (40, 40, 40), 1, AA)

    def _draw_hud(self, img: np.ndarray, frame: Frame) -> None:
        text = f"step {frame.step:6d}   t = {frame.time:7.2f} s"
        if frame.planner_step is not None:
            text += f"   planner step {frame.planner_step}"
            if frame.optimiser and frame.best_fitness is not None:
                text += f" ({frame.optimiser}, best {frame.best_fitness:.4g})"
            elif frame.optimiser:
                text += f" ({frame.optimiser})"
        self._text(img, text, self._hud_org, 0.9)


LAMP_GLOW = (120, 215, 250)  # BGR
LAMP_CORE = (60, 200, 255)


def robot_pixel(renderer: TopDownRenderer, x_mm: float, y_mm: float) -> tuple[int, int]:
    """Integer pixel (column, row) of a world point in ``renderer``'s images."""
    px = renderer.to_px(np.array([x_mm, y_mm]))
    return int(math.floor(px[0])), int(math.floor(px[1]))
