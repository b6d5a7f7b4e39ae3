"""Glare: a ceiling light mirrored in a shiny plate, a highlight that moves with the camera."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

MIN_VISIBLE = 1.0  # grey levels: a highlight fainter than this everywhere is not drawn


@dataclass(frozen=True)
class Glare:
    """A light at ``light_wall_m`` (wall frame) seen mirrored in the plate: a soft highlight of
    ``peak`` grey levels, ``sigma_m`` wide along u and v (a brushed plate smears it)."""

    light_wall_m: tuple[float, float, float]
    peak: float
    sigma_m: tuple[float, float]
    tint: tuple[float, float, float]  # BGR weights of the highlight's colour

    def centre_uv_m(
        self, camera_wall_m: tuple[float, float, float], surface_m: float
    ) -> tuple[float, float]:
        """Where the mirrored light appears on the surface at height ``surface_m``: the point
        on the line from the camera to the light's mirror image."""
        cu, cv_, cn = camera_wall_m
        lu, lv, ln = self.light_wall_m
        s = (cn - surface_m) / max((cn - surface_m) + (ln - surface_m), 1e-9)
        return cu + s * (lu - cu), cv_ + s * (lv - cv_)


def add_glare(
    image: np.ndarray,
    glare: Glare,
    a: np.ndarray,
    b: np.ndarray,
    camera_wall_m: tuple[float, float, float],
    surface_m: float,
) -> None:
    """Brighten ``image`` in place, whose pixels' rays (a, b) meet the surface at height
    ``surface_m`` at u = cu + dh·a, v = cv + dh·b (dh = surface height − camera height)."""
    cu, cv_, cn = camera_wall_m
    gu, gv = glare.centre_uv_m(camera_wall_m, surface_m)
    dh = np.float32(surface_m - cn)
    du = (a * dh + np.float32(cu - gu)) * np.float32(1.0 / glare.sigma_m[0])
    dv = (b * dh + np.float32(cv_ - gv)) * np.float32(1.0 / glare.sigma_m[1])
    weight = np.exp(np.float32(-0.5) * (du * du + dv * dv)) * np.float32(glare.peak)
    if float(weight.max()) < MIN_VISIBLE:
        return
    highlight = (weight[:, :, None] * np.asarray(glare.tint, np.float32)).astype(np.uint8)
    cv2.add(image, highlight, dst=image)
