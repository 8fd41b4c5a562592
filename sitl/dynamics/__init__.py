"""Plant models of the SITL, as strict-feedback systems.

A plant of order n and width m has state X = [x_1, ..., x_n], each x_i in R^m, and

    x_i' = x_{i+1} + f_i(x_i) + Delta_i(t, X),   i = 1..n-1
    x_n' = B u + f_n(x_n) + Delta_n(t, X)

with f_i and B known to the controller (the *model*) and Delta_i not (the *plant*
has them). Each airframe module provides three classes, registered in ``PLANTS``:

* a frozen parameter dataclass, built from the configuration's keyword arguments;
* a plant, ``Plant(params, disturbance=None)``, with ``derivative(t, x, u)``,
  ``state_size``, ``order``, ``width`` and ``true_lumped(t, x, u, model) -> (n, m)``;
* a nominal model, ``Model(params)``, with ``order``, ``width``, ``drift(i, x_i)``,
  ``drift_is_zero(i)`` and ``input_matrix()`` (what the controller is given).

Adding an airframe is one new module plus one ``PLANTS`` entry.
"""

from __future__ import annotations

from dataclasses import dataclass

from .chain3 import Chain3Model, Chain3Params, Chain3Plant
from .paper_attitude import AttitudeParams, PaperAttitudeModel, PaperAttitudePlant

__all__ = ["PlantEntry", "PLANTS"]


@dataclass(frozen=True)
class PlantEntry:
    """The three classes making up one airframe in the registry."""

    params: type
    plant: type
    model: type


PLANTS: dict[str, PlantEntry] = {
    "paper_attitude": PlantEntry(AttitudeParams, PaperAttitudePlant, PaperAttitudeModel),
    "chain3": PlantEntry(Chain3Params, Chain3Plant, Chain3Model),
}
