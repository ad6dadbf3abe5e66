"""The product `pushbroom.restore.restore` returns: its image and its predicted MTF and noise."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from pushbroom.restoration._filter import _Chain
from pushbroom.sensor import Sensor


@dataclass(frozen=True)
class Product:
    """What `restore` returns: the product image and its predicted MTF and noise.

    Parameters
    ----------
    image : (rows, cols[, bands]) ndarray of float64
        The product; pixel ``(row, col)`` is centred at
        ``origin + (col X, row X)``.
    pixel_size : float
        ``X``, length units (the unit of the positions).
    origin : (2,) ndarray
        Position (x, y) of pixel (0, 0), in the positions' frame.
    kernel : str
        The resampling method (one of `KERNELS`).
    target : Target or None
        The target MTF of the deconvolution (None: resampling only).
    noise : float
        Noise standard deviation per sample assumed by the filter, charge units.
    scene_power, scene_exponent : float
        The scene spectrum model ``P_ref (|w| / w_ref)^(-beta)`` of the Wiener
        filter, ``w_ref = 1/(2X)``; `scene_power` in charge units^2 times
        length units^2 (nan without a target: no filter).
    noise_gain : float
        Product noise standard deviation per sample noise standard deviation,
        for the linear chain (resampling and deconvolution).
    denoise : str or None
        The denoiser applied after the linear chain (None: none).
    lattice_vectors : (2, 2) ndarray
        Rows ``r1', r2'`` of the lattice of all samples (`union_lattice`).
    arrays : int
        Number of arrays merged.
    sensor : Sensor
        The sensor that took the samples.
    _chain : object
        The linear chain (resampling kernel, grid and Wiener filter) behind
        the predictions; built by `restore`.
    mask : (rows, cols) ndarray of bool or None
        True where a nodata (NaN) sample reaches the product pixel (within
        the resampling kernel's reach, or the recovery filter's footprint for
        the exact kernel and a deconvolution, `pushbroom.nodata`); those
        pixels of `image` are NaN. None when every sample had data.
    """

    image: npt.NDArray[np.float64]
    pixel_size: float
    origin: npt.NDArray[np.float64]
    kernel: str
    target: object | None
    noise: float
    scene_power: float
    scene_exponent: float
    noise_gain: float
    denoise: str | None
    lattice_vectors: npt.NDArray[np.float64]
    arrays: int
    sensor: Sensor
    _chain: _Chain = field(repr=False, compare=False)
    mask: npt.NDArray[np.bool_] | None = None

    @property
    def nyquist(self) -> float:
        """``1/(2X)``, cycles per length unit."""
        return 0.5 / self.pixel_size

    def transfer(self, wx: npt.ArrayLike, wy: npt.ArrayLike) -> npt.NDArray[np.complex128]:
        """Predicted complex transfer ``H K D_X`` of the product at image-frame frequencies.

        Parameters
        ----------
        wx, wy : array_like
            Image-frame frequencies, cycles per length unit; broadcast
            against each other.

        Returns
        -------
        ndarray of complex
            ``H(w) K_c(w) D_X(w)``: the sensor's transfer (eqs. (18)-(19),
            guard off), the resampling kernel's (with its replicas that the
            grid folds onto `w`) and the filter's periodic response.
        """
        return self._chain.transfer(wx, wy)

    def mtf(self, wx: npt.ArrayLike, wy: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Predicted product MTF ``|transfer(wx, wy)|``: what a slanted edge measures (docs/theory.md sec. 7).

        Parameters
        ----------
        wx, wy : array_like
            As in `transfer` (broadcast).

        Returns
        -------
        ndarray of float
        """
        return np.abs(self._chain.transfer(wx, wy))

    def mtf_polar(self, w: npt.ArrayLike, phi: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Predicted product MTF at frequency `w` along the direction `phi`.

        Parameters
        ----------
        w : array_like
            Frequency, cycles per length unit.
        phi : array_like
            Direction, degrees from the array direction **i** (broadcast
            against `w`).

        Returns
        -------
        ndarray of float
            `mtf` at ``w (cos, sin)(phi + array_angle)``.
        """
        w = np.asarray(w, float)
        ang = np.radians(np.asarray(phi, float) + self.sensor.array_angle)
        return self.mtf(w * np.cos(ang), w * np.sin(ang))

    def cutoff(self, phi: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Distance ``w_cut(phi)`` to the edge of the samples' cell along `phi`, cycles per length unit.

        Parameters
        ----------
        phi : array_like
            Direction, degrees from the array direction **i**.

        Returns
        -------
        ndarray of float
            ``min_k 1 / (2 |u . r_k'|)``, ``u`` the unit vector along `phi`
            and ``r_k'`` the rows of `lattice_vectors` (the open cell of
            eq. (13)).
        """
        ang = np.radians(np.asarray(phi, float) + self.sensor.array_angle)
        u = np.stack([np.cos(ang), np.sin(ang)], -1)
        r = np.abs(u @ np.asarray(self.lattice_vectors, float).T)
        with np.errstate(divide="ignore"):
            return np.min(0.5 / r, axis=-1)

    def metadata(self) -> dict:
        """The product's parameters as plain values (JSON-ready)."""
        return {
            "pixel_size": self.pixel_size,
            "origin": [float(v) for v in self.origin],
            "shape": list(self.image.shape),
            "kernel": self.kernel,
            "target": None if self.target is None else (
                self.target.to_dict() if hasattr(self.target, "to_dict") else repr(self.target)),
            "noise_sigma": self.noise,
            "scene_power": None if math.isnan(self.scene_power) else self.scene_power,
            "scene_exponent": self.scene_exponent,
            "noise_gain": self.noise_gain,
            "denoise": self.denoise,
            "lattice_vectors": np.asarray(self.lattice_vectors, float).tolist(),
            "arrays": self.arrays,
        }
