"""Independent numpy forward passes of the fully connected heads, for "by hand" targets.

Imported by the math tests as ``from numpy_nets import ...`` (pytest puts this folder
on sys.path); only the image-free variant is computed by hand (features = scaled sensors).
"""

from __future__ import annotations

import numpy as np


def _np(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float64)


def linear(x: np.ndarray, layer) -> np.ndarray:
    return x @ _np(layer.weight).T + _np(layer.bias)


def relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def mlp(x: np.ndarray, module) -> np.ndarray:
    layers = list(module.layers)
    for layer in layers[:-1]:
        x = relu(linear(x, layer))
    return linear(x, layers[-1])


def critic(features: np.ndarray, action: np.ndarray, module) -> np.ndarray:
    """ActionCritic: the action is concatenated at hidden layer ``action_layer``."""
    x = features
    for i, layer in enumerate(module.layers):
        if i == module.action_layer:
            x = np.concatenate([x, action], axis=1)
        x = relu(linear(x, layer))
    return linear(x, module.out)


def grouped_actor(features: np.ndarray, g: int, module) -> np.ndarray:
    """Actor g of a GroupedMlp followed by tanh."""
    x = features
    n = len(module.weights)
    for i, (w, b) in enumerate(zip(module.weights, module.biases, strict=True)):
        x = x @ _np(w)[g] + _np(b)[g]
        if i < n - 1:
            x = relu(x)
    return np.tanh(x)


def scaled_sensors(sensors: np.ndarray, scale) -> np.ndarray:
    return sensors.astype(np.float64) / np.asarray(scale, dtype=np.float64)
