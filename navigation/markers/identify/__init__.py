"""Geometric marker identification: seed triangles, hypotheses, gates, exclusive choice.

`identifier` (the `Identifier` and public names), `config` (noise model, tolerances, result),
`seeds` (triangle tables), `verify` (batched fit and gates), `select` (global exclusive
choice), `prior` (continuity), `clusters` (the isolated-marker shortcut).
"""
