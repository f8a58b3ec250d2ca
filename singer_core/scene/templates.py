"""Object templates: furniture and street objects composed of box / cylinder / sphere parts.

Each template maps an optional main colour to a list of `PartParams` in the object frame (x forward,
y right, z down, origin at the base centre on the floor), at real-world size in metres; the object's
``scale`` and ``yaw_deg`` are applied by the builder. Helpers take ``at = (x, y, bottom)`` with
``bottom`` the height of the part's underside above the floor, which reads more naturally than the
negative z of the part centre.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from singer_core.scene.part import PartParams

Color = list[float]
BLACK, DARK, STEEL, WHITE = [0.08, 0.08, 0.09], [0.2, 0.2, 0.22], [0.55, 0.57, 0.6], [0.92, 0.92, 0.9]
WOOD, LIGHT_WOOD, GREEN = [0.55, 0.38, 0.24], [0.75, 0.62, 0.45], [0.22, 0.48, 0.2]


def _box(size, at=(0.0, 0.0, 0.0), color=STEEL, texture="plain", tscale=0.2, rot=(0.0, 0.0, 0.0)) -> PartParams:
    return PartParams("box", [float(v) for v in size], [at[0], at[1], -(at[2] + size[2] / 2)], list(rot),
                    list(color), texture, tscale)


def _cyl(d, h, at=(0.0, 0.0, 0.0), color=STEEL, texture="plain", tscale=0.2, rot=(0.0, 0.0, 0.0)) -> PartParams:
    """Vertical cylinder of diameter d (or (dx, dy)) and height h."""
    dx, dy = (d, d) if np.isscalar(d) else d
    return PartParams("cylinder", [dx, dy, h], [at[0], at[1], -(at[2] + h / 2)], list(rot), list(color), texture, tscale)


def _wheel(d, w, at, color=BLACK) -> PartParams:
    """Cylinder with its axis along y (rolled 90 deg), centre at height at[2]."""
    return PartParams("cylinder", [d, d, w], [at[0], at[1], -at[2]], [90.0, 0.0, 0.0], list(color), "plain", 0.2)


def _sph(size, at=(0.0, 0.0, 0.0), color=GREEN, texture="leaves", tscale=0.15) -> PartParams:
    return PartParams("sphere", [float(v) for v in size], [at[0], at[1], -(at[2] + size[2] / 2)], [0.0, 0.0, 0.0],
                    list(color), texture, tscale)


def _legs(dx: float, dy: float, h: float, w: float = 0.05, color=WOOD, texture="plain") -> list[PartParams]:
    return [_box([w, w, h], (sx * dx, sy * dy, 0.0), color, texture) for sx in (-1, 1) for sy in (-1, 1)]


def _ring(n: int, radius: float, seg: tuple[float, float], bottom: float, color, texture="noise") -> list[PartParams]:
    """n boxes (radial depth seg[0], height seg[1]) tangent to a circle: a rim or a low wall."""
    length = 2 * np.pi * radius / n * 1.05
    return [_box([seg[0], length, seg[1]], (radius * np.cos(a), radius * np.sin(a), bottom), color, texture, 0.3,
                 rot=(0.0, 0.0, float(np.rad2deg(a))))
            for a in np.arange(n) * 2 * np.pi / n]


def _shade(c: Color, k: float) -> Color:
    """Colour scaled by k and clipped to rgb 0..1 (darker/lighter variants of the main colour)."""
    return [float(min(1.0, v * k)) for v in c]


def _c(color: Color | None, default: Color) -> Color:
    return list(color) if color is not None else default


# --- indoor ----------------------------------------------------------------------------------------
def office_chair(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.15, 0.15, 0.18])
    star = [_box([0.34, 0.05, 0.04], (0.17 * np.cos(a), 0.17 * np.sin(a), 0.05), DARK,
                 rot=(0.0, 0.0, float(np.rad2deg(a)))) for a in np.arange(5) * 2 * np.pi / 5]
    casters = [_sph([0.05, 0.05, 0.05], (0.32 * np.cos(a), 0.32 * np.sin(a), 0.0), BLACK, "plain")
               for a in np.arange(5) * 2 * np.pi / 5]
    return star + casters + [
        _cyl(0.06, 0.36, (0.0, 0.0, 0.08), STEEL, "metal"),
        _box([0.5, 0.5, 0.08], (0.0, 0.0, 0.44), c, "fabric", 0.1),
        _box([0.07, 0.46, 0.55], (-0.25, 0.0, 0.55), c, "fabric", 0.1),
        _box([0.3, 0.05, 0.04], (0.0, -0.26, 0.66), DARK), _box([0.3, 0.05, 0.04], (0.0, 0.26, 0.66), DARK),
        _box([0.04, 0.04, 0.14], (0.0, -0.26, 0.52), DARK), _box([0.04, 0.04, 0.14], (0.0, 0.26, 0.52), DARK),
    ]


def dining_chair(color: Color | None = None) -> list[PartParams]:
    c = _c(color, WOOD)
    return _legs(0.19, 0.19, 0.45, 0.04, c) + [
        _box([0.44, 0.44, 0.04], (0.0, 0.0, 0.45), c, "wood", 0.08),
        _box([0.04, 0.44, 0.45], (-0.2, 0.0, 0.49), c, "wood", 0.08),
    ]


def stool(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.7, 0.2, 0.15])
    return _legs(0.13, 0.13, 0.68, 0.035, STEEL) + [_cyl(0.38, 0.06, (0.0, 0.0, 0.68), c, "fabric", 0.1),
                                                     _box([0.3, 0.3, 0.02], (0.0, 0.0, 0.25), STEEL)]


def desk(color: Color | None = None) -> list[PartParams]:
    """1.4 m wide along y; the user sits on the +x side (the modesty panel is at the back, -x)."""
    c = _c(color, LIGHT_WOOD)
    return _legs(0.31, 0.65, 0.72, 0.05, DARK) + [
        _box([0.7, 1.4, 0.04], (0.0, 0.0, 0.72), c, "wood", 0.12),
        _box([0.6, 0.42, 0.6], (-0.02, 0.42, 0.08), c, "wood", 0.12),
        _box([0.02, 1.2, 0.35], (-0.32, 0.0, 0.35), c),
    ]


def table(color: Color | None = None) -> list[PartParams]:
    c = _c(color, WOOD)
    return _legs(0.7, 0.4, 0.73, 0.07, c) + [_box([1.6, 0.95, 0.05], (0.0, 0.0, 0.73), c, "wood", 0.15)]


def coffee_table(color: Color | None = None) -> list[PartParams]:
    c = _c(color, WOOD)
    return _legs(0.25, 0.5, 0.4, 0.05, c) + [_box([0.6, 1.1, 0.04], (0.0, 0.0, 0.4), c, "wood", 0.12),
                                             _box([0.5, 1.0, 0.02], (0.0, 0.0, 0.1), c, "wood", 0.12)]


def monitor(color: Color | None = None) -> list[PartParams]:
    c = _c(color, BLACK)
    return [_box([0.22, 0.2, 0.015], (-0.03, 0.0, 0.0), c), _box([0.04, 0.07, 0.3], (-0.05, 0.0, 0.015), c),
            _box([0.03, 0.62, 0.38], (0.0, 0.0, 0.12), c),
            _box([0.004, 0.58, 0.34], (0.017, 0.0, 0.14), [0.2, 0.35, 0.6], "noise", 0.1)]


def tv(color: Color | None = None) -> list[PartParams]:
    c = _c(color, BLACK)
    return [_box([0.25, 0.4, 0.02], (0.0, 0.0, 0.0), c), _box([0.05, 0.1, 0.12], (-0.02, 0.0, 0.02), c),
            _box([0.05, 1.25, 0.72], (0.0, 0.0, 0.1), c),
            _box([0.004, 1.2, 0.67], (0.027, 0.0, 0.125), [0.1, 0.12, 0.2], "noise", 0.3)]


def media_console(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.3, 0.22, 0.16])
    return [_box([0.42, 1.7, 0.48], (0.0, 0.0, 0.04), c, "wood", 0.15), *_legs(0.17, 0.8, 0.04, 0.04, DARK),
            _box([0.005, 0.8, 0.35], (0.212, -0.4, 0.1), [0.2, 0.15, 0.1]),
            _box([0.005, 0.8, 0.35], (0.212, 0.4, 0.1), [0.2, 0.15, 0.1])]


def bookshelf(color: Color | None = None) -> list[PartParams]:
    c = _c(color, WOOD)
    parts = [_box([0.32, 0.03, 1.8], (0.0, sy * 0.435, 0.0), c, "wood", 0.1) for sy in (-1, 1)]
    parts.append(_box([0.02, 0.9, 1.8], (-0.15, 0.0, 0.0), c, "wood", 0.1))
    parts += [_box([0.32, 0.84, 0.025], (0.0, 0.0, h), c, "wood", 0.1) for h in (0.02, 0.45, 0.9, 1.35, 1.775)]
    palette = [[0.7, 0.15, 0.12], [0.15, 0.3, 0.6], [0.85, 0.75, 0.3], [0.2, 0.5, 0.3], [0.9, 0.9, 0.85],
               [0.45, 0.2, 0.45]]
    widths = [0.06, 0.045, 0.08, 0.05, 0.07, 0.04, 0.065, 0.055]
    for s, shelf in enumerate((0.045, 0.475, 0.925, 1.375)):
        y = -0.4
        for b, w in enumerate(widths[: 5 + s % 3]):
            h = 0.24 + 0.03 * ((b + s) % 4)
            parts.append(_box([0.22, w, h], (0.02, y + w / 2, shelf), palette[(b + 2 * s) % len(palette)]))
            y += w + 0.012
    return parts


def cabinet(color: Color | None = None) -> list[PartParams]:
    c = _c(color, STEEL)
    parts = [_box([0.6, 0.46, 1.32], (0.0, 0.0, 0.0), c, "metal", 0.3)]
    for k in range(4):
        bottom = 0.04 + k * 0.32
        parts += [_box([0.01, 0.42, 0.28], (0.305, 0.0, bottom), _shade(c, 0.9)),
                  _box([0.03, 0.12, 0.025], (0.32, 0.0, bottom + 0.2), DARK)]
    return parts


def fridge(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.88, 0.89, 0.9])
    return [_box([0.7, 0.75, 1.8], (0.0, 0.0, 0.0), c, "metal", 0.4),
            _box([0.01, 0.72, 0.02], (0.355, 0.0, 1.2), DARK),
            _box([0.04, 0.03, 0.4], (0.37, 0.3, 1.3), STEEL), _box([0.04, 0.03, 0.5], (0.37, 0.3, 0.5), STEEL)]


def kitchen_counter(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.85, 0.85, 0.82])
    parts = [_box([0.6, 2.4, 0.86], (0.0, 0.0, 0.0), c, "noise", 0.3),
             _box([0.64, 2.44, 0.04], (0.02, 0.0, 0.86), [0.25, 0.25, 0.27], "noise", 0.05),
             _box([0.45, 0.55, 0.01], (0.05, 0.5, 0.9), STEEL, "metal")]
    parts += [_box([0.01, 0.58, 0.7], (0.305, y, 0.08), _shade(c, 0.92)) for y in (-0.9, -0.3, 0.3, 0.9)]
    return parts


def sofa(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.3, 0.36, 0.55])
    return [_box([0.9, 2.0, 0.25], (0.0, 0.0, 0.1), c, "fabric", 0.1),
            _box([0.7, 0.9, 0.15], (0.08, -0.46, 0.35), c, "fabric", 0.1),
            _box([0.7, 0.9, 0.15], (0.08, 0.46, 0.35), c, "fabric", 0.1),
            _box([0.22, 2.0, 0.5], (-0.34, 0.0, 0.35), c, "fabric", 0.1),
            _box([0.9, 0.18, 0.3], (0.0, -0.91, 0.35), c, "fabric", 0.1),
            _box([0.9, 0.18, 0.3], (0.0, 0.91, 0.35), c, "fabric", 0.1), *_legs(0.4, 0.9, 0.1, 0.05, DARK)]


def armchair(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.6, 0.3, 0.2])
    return [_box([0.85, 0.85, 0.3], (0.0, 0.0, 0.1), c, "fabric", 0.1),
            _box([0.2, 0.85, 0.45], (-0.32, 0.0, 0.4), c, "fabric", 0.1),
            _box([0.85, 0.15, 0.25], (0.0, -0.35, 0.4), c, "fabric", 0.1),
            _box([0.85, 0.15, 0.25], (0.0, 0.35, 0.4), c, "fabric", 0.1), *_legs(0.36, 0.36, 0.1, 0.05, DARK)]


def floor_lamp(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.95, 0.9, 0.72])
    return [_cyl(0.3, 0.03, (0.0, 0.0, 0.0), DARK), _cyl(0.03, 1.45, (0.0, 0.0, 0.03), STEEL, "metal"),
            _cyl(0.42, 0.32, (0.0, 0.0, 1.42), c, "fabric", 0.05)]


def potted_plant(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.72, 0.38, 0.22])
    return [_cyl(0.36, 0.36, (0.0, 0.0, 0.0), c, "noise", 0.1), _cyl(0.33, 0.01, (0.0, 0.0, 0.36), [0.25, 0.17, 0.1]),
            _cyl(0.03, 0.35, (0.0, 0.0, 0.36), [0.3, 0.25, 0.12]),
            _sph([0.55, 0.55, 0.5], (0.0, 0.0, 0.55)), _sph([0.35, 0.35, 0.35], (0.12, -0.1, 0.9), [0.28, 0.55, 0.22]),
            _sph([0.3, 0.3, 0.3], (-0.12, 0.12, 0.85), [0.2, 0.42, 0.18])]


def whiteboard(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.96, 0.96, 0.96])
    return [_box([0.03, 1.8, 1.1], (0.0, 0.0, 0.9), STEEL, "metal"), _box([0.005, 1.72, 1.02], (0.017, 0.0, 0.94), c),
            _box([0.06, 1.6, 0.02], (0.03, 0.0, 0.9), STEEL),
            _box([0.006, 0.5, 0.02], (0.02, -0.4, 1.7), [0.1, 0.2, 0.7]),
            _box([0.006, 0.35, 0.02], (0.02, 0.2, 1.55), [0.7, 0.1, 0.1])]


def water_cooler(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.3, 0.55, 0.85])
    return [_box([0.32, 0.32, 1.0], (0.0, 0.0, 0.0), WHITE, "plain"),
            _cyl(0.27, 0.45, (0.0, 0.0, 1.0), c, "noise", 0.1),
            _box([0.04, 0.08, 0.06], (0.18, 0.0, 0.75), DARK)]


def printer(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.85, 0.85, 0.83])
    return [_box([0.5, 0.6, 0.75], (0.0, 0.0, 0.0), [0.35, 0.35, 0.37], "metal", 0.3),
            _box([0.5, 0.55, 0.35], (0.0, 0.0, 0.75), c), _box([0.25, 0.4, 0.02], (0.2, 0.0, 0.9), WHITE),
            _box([0.01, 0.15, 0.08], (0.25, 0.18, 1.0), [0.2, 0.4, 0.3])]


def rug(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.6, 0.2, 0.2])
    return [_box([2.0, 2.8, 0.012], (0.0, 0.0, 0.004), c, "stripes", 0.25)]


# --- warehouse ---------------------------------------------------------------------------------------
def storage_rack(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.85, 0.45, 0.1])
    parts = [_box([0.08, 0.08, 2.4], (sx * 0.46, sy * 1.21, 0.0), [0.15, 0.3, 0.65], "metal", 0.3)
             for sx in (-1, 1) for sy in (-1, 1)]
    box_color = [0.7, 0.55, 0.35]
    for k, h in enumerate((0.15, 1.0, 1.85)):
        parts += [_box([0.06, 2.4, 0.1], (sx * 0.46, 0.0, h), c) for sx in (-1, 1)]
        parts.append(_box([0.9, 2.36, 0.02], (0.0, 0.0, h + 0.1), [0.62, 0.5, 0.36], "wood", 0.15))
        for j, y in enumerate((-0.75, 0.1, 0.8)[: 3 - k % 2]):
            parts.append(_box([0.6, 0.5, 0.4 - 0.05 * j], (0.0, y, h + 0.12), box_color, "noise", 0.2))
    return parts


def cardboard_box(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.72, 0.56, 0.36])
    return [_box([0.6, 0.5, 0.45], (0.0, 0.0, 0.0), c, "noise", 0.2),
            _box([0.6, 0.07, 0.004], (0.0, 0.0, 0.45), [0.85, 0.75, 0.55])]


def pallet(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.72, 0.6, 0.44])
    parts = [_box([1.2, 0.1, 0.1], (0.0, y, 0.0), c, "wood", 0.1) for y in (-0.45, 0.0, 0.45)]
    parts += [_box([0.14, 1.0, 0.022], (x, 0.0, 0.1), c, "wood", 0.1) for x in np.linspace(-0.53, 0.53, 5)]
    return parts


def barrel(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.75, 0.12, 0.1])
    return [_cyl(0.58, 0.88, (0.0, 0.0, 0.0), c, "metal", 0.3),
            _cyl(0.6, 0.03, (0.0, 0.0, 0.28), _shade(c, 0.8)), _cyl(0.6, 0.03, (0.0, 0.0, 0.58), _shade(c, 0.8)),
            _cyl(0.06, 0.01, (0.15, 0.1, 0.88), DARK)]


def forklift(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.95, 0.7, 0.1])
    wheels = [_wheel(0.5, 0.2, (x, y, 0.25)) for x in (-0.6, 0.55) for y in (-0.5, 0.5)]
    return wheels + [
        _box([1.9, 1.05, 0.75], (0.0, 0.0, 0.2), c, "metal", 0.4),
        _box([0.6, 1.0, 0.5], (-0.6, 0.0, 0.95), DARK),
        *[_box([0.06, 0.06, 1.2], (sx * 0.45, sy * 0.48, 0.95), BLACK) for sx in (-1, 1) for sy in (-1, 1)],
        _box([1.05, 1.05, 0.05], (0.0, 0.0, 2.15), BLACK),
        _box([0.1, 0.9, 2.1], (1.05, 0.0, 0.05), DARK, "metal"),
        _box([1.0, 0.12, 0.05], (1.6, -0.3, 0.08), STEEL), _box([1.0, 0.12, 0.05], (1.6, 0.3, 0.08), STEEL),
    ]


def traffic_cone(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [1.0, 0.42, 0.05])
    tiers = [_cyl(d, 0.16, (0.0, 0.0, 0.03 + 0.16 * k), WHITE if k == 2 else c)
             for k, d in enumerate((0.3, 0.24, 0.18, 0.12))]
    return [_box([0.4, 0.4, 0.03], (0.0, 0.0, 0.0), c), *tiers]


def ladder(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.8, 0.8, 0.78])
    parts = [_box([0.06, 0.04, 2.0], (0.0, sy * 0.22, 0.0), c, "metal", rot=(0.0, -12.0, 0.0)) for sy in (-1, 1)]
    parts += [_box([0.05, 0.44, 0.03], (-0.035 * k + 0.1, 0.0, 0.1 + 0.28 * k), c, rot=(0.0, -12.0, 0.0))
              for k in range(7)]
    return parts


# --- outdoor -----------------------------------------------------------------------------------------
def tree(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.22, 0.46, 0.18])
    return [_cyl(0.3, 2.4, (0.0, 0.0, 0.0), [0.4, 0.28, 0.18], "wood", 0.08),
            _sph([2.2, 2.2, 1.8], (0.0, 0.0, 2.0), c), _sph([1.5, 1.5, 1.3], (0.25, -0.2, 3.3), _shade(c, 1.15)),
            _sph([1.4, 1.4, 1.2], (-0.4, 0.4, 2.7), _shade(c, 0.85))]


def pine_tree(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.12, 0.34, 0.18])
    tiers = [_cyl(d, 0.7, (0.0, 0.0, 1.0 + 0.6 * k), c, "leaves", 0.15)
             for k, d in enumerate((2.0, 1.6, 1.2, 0.8, 0.4))]
    return [_cyl(0.25, 1.2, (0.0, 0.0, 0.0), [0.38, 0.26, 0.16], "wood", 0.08), *tiers]


def bush(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.25, 0.5, 0.2])
    return [_sph([1.1, 1.0, 0.8], (0.0, 0.0, 0.0), c), _sph([0.7, 0.7, 0.6], (0.25, 0.3, 0.25), _shade(c, 1.1))]


def bench(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.6, 0.42, 0.25])
    parts = [_box([0.12, 1.6, 0.03], (x, 0.0, 0.43), c, "wood", 0.1) for x in (-0.15, 0.0, 0.15)]
    parts += [_box([0.03, 1.6, 0.1], (-0.24, 0.0, h), c, "wood", 0.1) for h in (0.55, 0.7)]
    for y in (-0.7, 0.7):
        parts += [_box([0.45, 0.05, 0.04], (0.0, y, 0.39), DARK), _box([0.05, 0.05, 0.43], (0.17, y, 0.0), DARK),
                  _box([0.05, 0.05, 0.85], (-0.2, y, 0.0), DARK)]
    return parts


def picnic_table(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.65, 0.48, 0.3])
    parts = [_box([0.8, 1.8, 0.04], (0.0, 0.0, 0.72), c, "wood", 0.12)]
    parts += [_box([0.28, 1.8, 0.04], (sx * 0.62, 0.0, 0.43), c, "wood", 0.12) for sx in (-1, 1)]
    for y in (-0.7, 0.7):
        parts += [_box([0.06, 0.08, 0.8], (sx * 0.2, y, -0.03), c, rot=(0.0, sx * 28.0, 0.0)) for sx in (-1, 1)]
        parts.append(_box([1.5, 0.08, 0.06], (0.0, y, 0.37), c))
    return parts


def lamp_post(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.13, 0.17, 0.15])
    return [_cyl(0.28, 0.3, (0.0, 0.0, 0.0), c), _cyl(0.1, 3.3, (0.0, 0.0, 0.3), c, "metal"),
            _box([0.3, 0.3, 0.4], (0.0, 0.0, 3.6), [1.0, 0.92, 0.65]), _box([0.4, 0.4, 0.06], (0.0, 0.0, 4.0), c)]


def trash_can(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.3, 0.4, 0.32])
    return [_cyl(0.5, 0.85, (0.0, 0.0, 0.0), c, "stripes", 0.08), _cyl(0.54, 0.04, (0.0, 0.0, 0.82), DARK),
            _sph([0.5, 0.5, 0.14], (0.0, 0.0, 0.82), c, "metal")]


def fountain(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.75, 0.73, 0.7])
    return [_cyl(3.0, 0.4, (0.0, 0.0, 0.0), c, "noise", 0.3),
            _cyl(2.7, 0.02, (0.0, 0.0, 0.4), [0.3, 0.5, 0.7], "noise", 0.2),
            *_ring(14, 1.43, (0.15, 0.15), 0.4, c),
            _cyl(0.4, 1.1, (0.0, 0.0, 0.42), c, "noise", 0.3), _cyl(1.1, 0.15, (0.0, 0.0, 1.5), c, "noise", 0.3),
            _cyl(0.9, 0.02, (0.0, 0.0, 1.65), [0.35, 0.55, 0.75]),
            _sph([0.35, 0.35, 0.6], (0.0, 0.0, 1.65), [0.7, 0.85, 0.95], "noise", 0.1)]


def planter(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.55, 0.52, 0.5])
    flowers = [_sph([0.3, 0.3, 0.25], (x, y, 0.5), col, "leaves", 0.05)
               for (x, y), col in zip([(-0.3, -0.6), (0.2, -0.15), (-0.15, 0.35), (0.25, 0.7)],
                                      [[0.85, 0.2, 0.3], [0.95, 0.8, 0.2], [0.7, 0.3, 0.8], [0.95, 0.5, 0.2]])]
    return [_box([1.0, 2.0, 0.5], (0.0, 0.0, 0.0), c, "noise", 0.3),
            _sph([0.9, 1.9, 0.35], (0.0, 0.0, 0.38), [0.25, 0.5, 0.2]), *flowers]


def bollard(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.25, 0.25, 0.27])
    return [_cyl(0.2, 0.9, (0.0, 0.0, 0.0), c, "metal"), _cyl(0.21, 0.08, (0.0, 0.0, 0.7), [0.95, 0.8, 0.1]),
            _sph([0.2, 0.2, 0.12], (0.0, 0.0, 0.85), c)]


def fire_hydrant(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.8, 0.1, 0.08])
    return [_cyl(0.3, 0.06, (0.0, 0.0, 0.0), c), _cyl(0.22, 0.55, (0.0, 0.0, 0.06), c, "metal"),
            _sph([0.24, 0.24, 0.2], (0.0, 0.0, 0.52), c),
            PartParams("cylinder", [0.1, 0.1, 0.38], [0.0, 0.0, -0.4], [90.0, 0.0, 0.0], list(c), "plain", 0.2),
            _cyl(0.04, 0.08, (0.0, 0.0, 0.7), STEEL)]


def dumpster(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.15, 0.4, 0.25])
    wheels = [_wheel(0.16, 0.06, (x, y, 0.08)) for x in (-0.7, 0.7) for y in (-0.5, 0.5)]
    return wheels + [_box([1.8, 1.1, 1.1], (0.0, 0.0, 0.15), c, "metal", 0.3),
                     _box([1.85, 1.15, 0.05], (0.0, 0.0, 1.25), _shade(c, 0.7), rot=(0.0, -3.0, 0.0))]


def car(color: Color | None = None) -> list[PartParams]:
    c = _c(color, [0.15, 0.3, 0.65])
    glass = [0.12, 0.16, 0.2]
    wheels = [_wheel(0.65, 0.24, (x, y, 0.325)) for x in (-1.35, 1.35) for y in (-0.78, 0.78)]
    return wheels + [
        _box([4.2, 1.76, 0.68], (0.0, 0.0, 0.3), c, "metal", 0.5),
        _box([2.1, 1.6, 0.52], (-0.25, 0.0, 0.98), c, "metal", 0.5),
        _box([0.01, 1.5, 0.42], (0.805, 0.0, 1.03), glass), _box([0.01, 1.5, 0.42], (-1.305, 0.0, 1.03), glass),
        _box([1.9, 0.01, 0.4], (-0.25, -0.805, 1.04), glass), _box([1.9, 0.01, 0.4], (-0.25, 0.805, 1.04), glass),
        *[_box([0.02, 0.3, 0.12], (2.1, y, 0.72), [1.0, 0.95, 0.8]) for y in (-0.6, 0.6)],  # headlights
        *[_box([0.02, 0.3, 0.1], (-2.1, y, 0.72), [0.8, 0.05, 0.05]) for y in (-0.6, 0.6)],  # tail lights
    ]


TEMPLATES: dict[str, Callable[[Color | None], list[PartParams]]] = {
    f.__name__: f
    for f in (
        office_chair, dining_chair, stool, desk, table, coffee_table, monitor, tv, media_console, bookshelf,
        cabinet, fridge, kitchen_counter, sofa, armchair, floor_lamp, potted_plant, whiteboard, water_cooler,
        printer, rug, storage_rack, cardboard_box, pallet, barrel, forklift, traffic_cone, ladder, tree,
        pine_tree, bush, bench, picnic_table, lamp_post, trash_can, fountain, planter, bollard, fire_hydrant,
        dumpster, car,
    )
}


def template_parts(name: str, color: Color | None = None) -> list[PartParams]:
    """Parts of template ``name`` (a key of TEMPLATES) with its main colour replaced by ``color``."""
    return TEMPLATES[name](color)
