"""What a policy observes: the observation spec and turning observations into tensors.

The simulator's observation is ``Dict(image=uint8 (k, 64, 64), sensors=float32 (6,))``
(``image`` absent in the image-free variant). Images stay uint8 here: networks scale
them to [0, 1] exactly once, inside ``agents.common.layers.image_to_float``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
import numpy.typing as npt
import torch

from hddpg.errors import ConfigError, HddpgError

IMAGE_SIZE = 64
"""Camera frames are 64×64 greyscale (§3.5, §5.5)."""

THESIS_ACTION_MAX = 5.0
"""Action values lie in [-5, 5] thesis units (§3.5); equals services.sim.units.THESIS_ACTION_MAX."""


Observation: TypeAlias = Mapping[str, npt.ArrayLike]
"""One observation: ``{"image": uint8 (k, 64, 64), "sensors": float32 (d,)}``, ``image``
absent in the image-free variant; ``ObsSpec.check`` checks it."""


class ObservationError(HddpgError, ValueError):
    """An observation does not match the ObsSpec (missing key, wrong shape or dtype)."""


@dataclass(frozen=True)
class ObsSpec:
    """Shape of what the agent sees.

    ``frame_stack`` is k, the number of stacked 64×64 frames (3 in §3/§4, 4 in §5);
    ``image`` False is the image-free variant (sensors only); ``sensor_dim`` is 6 on the
    robot (four ranges in metres, two wheel speeds in thesis units).
    """

    frame_stack: int
    image: bool
    sensor_dim: int = 6

    def __post_init__(self) -> None:
        if self.image and self.frame_stack < 1:
            raise ConfigError(f"ObsSpec.frame_stack: expected >= 1, got {self.frame_stack}")
        if self.sensor_dim < 0:
            raise ConfigError(f"ObsSpec.sensor_dim: expected >= 0, got {self.sensor_dim}")
        if not self.image and self.sensor_dim == 0:
            raise ConfigError("ObsSpec: an image-free spec needs sensor_dim >= 1")

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return (self.frame_stack, IMAGE_SIZE, IMAGE_SIZE)

    def check(self, obs: Observation) -> tuple[np.ndarray | None, np.ndarray]:
        """Validate one observation and return (image uint8 | None, sensors float32)."""
        if not isinstance(obs, Mapping):
            raise ObservationError(f"observation: expected a mapping, got {type(obs).__name__}")
        image = None
        if self.image:
            if "image" not in obs:
                raise ObservationError("observation: missing key 'image'")
            image = np.asarray(obs["image"])
            if image.shape != self.image_shape or image.dtype != np.uint8:
                raise ObservationError(
                    f"observation.image: expected uint8 {self.image_shape}, "
                    f"got {image.dtype} {image.shape}"
                )
        if "sensors" not in obs:
            raise ObservationError("observation: missing key 'sensors'")
        sensors = np.asarray(obs["sensors"], dtype=np.float32)
        if sensors.shape != (self.sensor_dim,):
            raise ObservationError(
                f"observation.sensors: expected shape ({self.sensor_dim},), got {sensors.shape}"
            )
        if not np.all(np.isfinite(sensors)):
            raise ObservationError("observation.sensors: values must be finite")
        return image, sensors

    def to_tensors(
        self, obs: Observation, device: torch.device
    ) -> tuple[torch.Tensor | None, torch.Tensor]:
        """One observation as a batch of one: (image uint8 (1,k,64,64) | None, sensors (1,d))."""
        image, sensors = self.check(obs)
        image_t = None if image is None else torch.from_numpy(image).to(device).unsqueeze(0)
        return image_t, torch.from_numpy(sensors).to(device).unsqueeze(0)
