"""Geometric marker identification: seed triangles, hypotheses, gates, exclusive choice.

Tables built once per marker set and configuration (:func:`build_tables`), then one pure
function per frame (:func:`identify`); :class:`Identifier` is its object form.  Modules,
lowest first: `config` (noise model, tolerances, the results the stages pass each other),
`prior` (continuity), `seeds` (steps 2–3: triangle tables, lookup, extension), `tables`
(marker tables, the frame's noise), `verify` (step 4: batched fit and gates), `select`
(step 5: global exclusive choice), `clusters` (the isolated-marker shortcut), `search`
(stages A and B of the seed-and-extend search) and `identifier` (the frame, the facade and
the functional entry point).  No module imports one above it.
"""

from navigation.markers.identify.config import Identification, IdentifyConfig, NoiseModel
from navigation.markers.identify.identifier import (
    Identifier,
    IdentifyTables,
    build_tables,
    get_identifier,
    identify,
    identify_markers,
)
from navigation.markers.identify.prior import PosePrior

__all__ = [
    "Identification",
    "Identifier",
    "IdentifyConfig",
    "IdentifyTables",
    "NoiseModel",
    "PosePrior",
    "build_tables",
    "get_identifier",
    "identify",
    "identify_markers",
]
