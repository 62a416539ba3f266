"""A colour machine-vision camera's sensor as the EMVA 1288 linear model: render in, 8-bit frame out.

The render is read as relative irradiance (255 = a white surface at the reference lighting), sampled
through an RGGB Bayer mosaic, turned into photons, electrons, noise and digital numbers, and
demosaiced again. The model, its defaults and their sources: docs/cameras.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, auto
from functools import cache
from statistics import NormalDist

import cv2
import numpy as np

__all__ = [
    "SensorConfig",
    "ShotNoise",
    "demosaic",
    "expose",
    "mosaic",
    "sensor_image",
    "sensor_rng",
    "standard_normal",
]

_SENSOR_STREAM = 1288  # keeps the sensor's draws apart from the other streams seeded by the run seed


class ShotNoise(Enum):
    """How photon shot noise is drawn."""

    GAUSSIAN = auto()  # its normal limit, variance = mean electrons: fast, the default
    POISSON = auto()  # exactly Poisson: the reference, ~10x slower


@dataclass(frozen=True)
class SensorConfig:
    """A sensor's EMVA 1288 parameters and the light that reaches it.

    Defaults are a Sony ICX625 CCD (docs/cameras.md gives each number's source).

    Parameters
    ----------
    quantum_efficiency : float
        eta, electrons per photon (ICX625: 0.47-0.57).
    dark_noise_e : float
        sigma_d, electrons rms: every noise but shot and quantisation noise (ICX625: 8-13 e-).
    full_well_e : float
        Saturation capacity, electrons (ICX625: 5.9-7 ke-).
    gain_dn_per_e : float
        K, the system gain, digital numbers per electron; 255 / full_well_e puts the well's
        saturation at the 8-bit output's (an assumption).
    black_level_dn : float
        mu_y.dark, the mean output with no light, DN (an assumption; cameras set a few DN so that
        dark noise is not clipped).
    photons_per_s_white : float
        Photons per pixel per second for a render value of 255 at lighting level 1 (an assumption:
        a white surface at 2 ms fills 70 % of the well, as an operator would set the aperture).
    shot_noise : ShotNoise
        How shot noise is drawn.
    """

    quantum_efficiency: float = 0.52
    dark_noise_e: float = 10.0
    full_well_e: float = 6375.0
    gain_dn_per_e: float = 0.04
    black_level_dn: float = 2.0
    photons_per_s_white: float = 0.7 * 6375.0 / (0.52 * 0.002)
    shot_noise: ShotNoise = ShotNoise.GAUSSIAN

    def __post_init__(self) -> None:
        if not 0.0 < self.quantum_efficiency <= 1.0:
            raise ValueError(f"quantum efficiency must be in (0, 1], got {self.quantum_efficiency}")
        for name in ("dark_noise_e", "black_level_dn"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("full_well_e", "gain_dn_per_e", "photons_per_s_white"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")

    def mean_electrons(self, irradiance: np.ndarray, exposure_s: float, lighting: float) -> np.ndarray:
        """mu_e = eta mu_p, the mean electrons of render values ``irradiance`` (0..255), before the
        well saturates."""
        scale = self.quantum_efficiency * self.photons_per_s_white * exposure_s * lighting / 255.0
        return np.asarray(irradiance, dtype=float) * scale


def sensor_rng(seed: int, throw_id: int, camera_index: int, frame: int) -> np.random.Generator:
    """The sensor noise stream of one camera frame: a frame's noise depends on nothing drawn before."""
    return np.random.default_rng([_SENSOR_STREAM, seed, throw_id, camera_index, frame])


@cache
def _normal_quantiles() -> np.ndarray:
    # 2^16 equiprobable standard normal quantiles, rescaled to unit variance (the tails beyond 4.3
    # sigma are cut): indexed by uniform 16-bit integers they draw normals several times faster
    # than numpy's ziggurat.
    p = (np.arange(65536) + 0.5) / 65536
    dist = NormalDist()
    z = np.array([dist.inv_cdf(x) for x in p])
    return (z / z.std()).astype(np.float32)


def standard_normal(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Independent standard normal float32 draws of ``shape``, quantised to 2^16 equiprobable values."""
    n = math.prod(shape)
    words = rng.bit_generator.random_raw(-(-n // 4)).view(np.uint16)[:n]  # four 16-bit draws per 64-bit word
    return np.take(_normal_quantiles(), words).reshape(shape)


def _levels(irradiance: np.ndarray) -> np.ndarray:
    """The irradiance at the render's resolution, 8-bit levels (C-contiguous uint8)."""
    if irradiance.dtype != np.uint8:
        irradiance = np.clip(np.rint(irradiance), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(irradiance)


def expose(
    irradiance: np.ndarray, config: SensorConfig, exposure_s: float, lighting: float, rng: np.random.Generator
) -> np.ndarray:
    """One exposure of a raw (single-channel) sensor: digital numbers y of each pixel, uint8.

    mu_y = mu_y.dark + K eta mu_p and sigma_y^2 = K^2 (sigma_d^2 + eta mu_p) + 1/12 (EMVA 1288),
    the electrons clipped at the full well and the output at 0..255. The irradiance is read in the
    render's 256 levels, so each level's mean and spread are looked up, not computed per pixel.

    Parameters
    ----------
    irradiance : array-like, shape (H, W)
        Relative irradiance per pixel (render values, 0..255; a float image is rounded to them).
    config : SensorConfig
    exposure_s : float
        Exposure time, s.
    lighting : float
        The light level relative to the reference (1 = reference).
    rng : numpy.random.Generator
        The frame's noise stream (``sensor_rng``).

    Raises
    ------
    ValueError
        If ``irradiance`` is not 2-D or ``exposure_s`` or ``lighting`` is not positive.
    """
    irradiance = np.asarray(irradiance)
    if irradiance.ndim != 2:
        raise ValueError(f"expected a raw (H, W) irradiance image, got shape {irradiance.shape}")
    if exposure_s <= 0 or lighting <= 0:
        raise ValueError(f"exposure and lighting must be > 0, got exposure_s={exposure_s}, lighting={lighting}")
    levels = _levels(irradiance)
    mu_e = config.mean_electrons(np.arange(256), exposure_s, lighting)
    K = config.gain_dn_per_e
    offset = config.black_level_dn + 0.5  # + 0.5, then truncation: rounding, 1/12 DN^2 of quantisation noise
    if config.shot_noise is ShotNoise.POISSON:
        y = rng.poisson(cv2.LUT(levels, mu_e)).astype(np.float32)
        y += np.float32(config.dark_noise_e) * standard_normal(levels.shape, rng)
        y *= np.float32(K)
        y += np.float32(offset)
    else:
        y = standard_normal(levels.shape, rng)
        y *= cv2.LUT(levels, (K * np.sqrt(mu_e + config.dark_noise_e**2)).astype(np.float32))
        y += cv2.LUT(levels, (K * mu_e + offset).astype(np.float32))
    # The well saturates (electrons beyond it are lost), then the 8-bit output does.
    np.clip(y, 0.0, min(K * config.full_well_e + offset, 255.99), out=y)
    return y.astype(np.uint8)


def mosaic(image: np.ndarray) -> np.ndarray:
    """The RGGB Bayer samples (H, W) of an (H, W, 3) RGB image: R at even rows and columns, B at odd
    ones, G elsewhere; H and W even."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] % 2 or image.shape[1] % 2:
        raise ValueError(f"expected an (H, W, 3) RGB image with H and W even, got shape {image.shape}")
    raw = np.empty(image.shape[:2], dtype=image.dtype)
    raw[0::2, 0::2] = image[0::2, 0::2, 0]
    raw[0::2, 1::2] = image[0::2, 1::2, 1]
    raw[1::2, 0::2] = image[1::2, 0::2, 1]
    raw[1::2, 1::2] = image[1::2, 1::2, 2]
    return raw


def demosaic(raw: np.ndarray) -> np.ndarray:
    """The (H, W, 3) RGB uint8 image of RGGB Bayer samples, bilinear as a camera's own ISP does."""
    # OpenCV names a Bayer pattern by its second row's second and third pixels: RGGB is its "BG".
    return cv2.cvtColor(raw, cv2.COLOR_BayerBG2RGB)


def sensor_image(
    render: np.ndarray, config: SensorConfig, exposure_s: float, lighting: float, rng: np.random.Generator
) -> np.ndarray:
    """A colour camera's 8-bit (H, W, 3) frame of an (H, W, 3) render (relative irradiance 0..255):
    mosaic, expose, demosaic."""
    return demosaic(expose(mosaic(render), config, exposure_s, lighting, rng))
