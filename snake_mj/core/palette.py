"""The robot palette: one colour per robot, shared by the MJCF models, figures, rerun and video.

Robot index ``j`` (0-based, the order of ``formation.robots``) gets matplotlib's ``tab10``
colour ``j mod 10``, so a robot has the same colour in every output. Only colour data lives
here; each presentation module converts it to its own format with the helpers below.
"""

from __future__ import annotations

ROBOT_RGB: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
"""Robot colours, RGB in 0-255 (matplotlib's tab10)."""

HEAD_SHADE = 0.55
"""A robot's head colour is its colour scaled by this (darker), in the models and the video."""

FRP_RGB = (20, 20, 20)
"""The formation reference point and the paths: near black."""


def robot_rgb(j: int) -> tuple[int, int, int]:
    """Colour of robot index ``j`` (0-based), RGB 0-255."""
    return ROBOT_RGB[j % len(ROBOT_RGB)]


def robot_rgb01(j: int) -> tuple[float, float, float]:
    """Colour of robot index ``j`` (0-based), RGB in [0, 1]."""
    r, g, b = robot_rgb(j)
    return (r / 255, g / 255, b / 255)


def robot_hex(j: int) -> str:
    """Colour of robot index ``j`` (0-based) as ``#rrggbb`` (matplotlib)."""
    return "#{:02x}{:02x}{:02x}".format(*robot_rgb(j))


def head_rgb01(j: int) -> tuple[float, float, float]:
    """Head colour of robot index ``j``, RGB in [0, 1]."""
    return tuple(HEAD_SHADE * c for c in robot_rgb01(j))  # type: ignore[return-value]
