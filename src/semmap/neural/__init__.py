"""Sem-SLAM (the third paper): a neural semantic field of multi-scale feature grids, fused by cross- and
self-attention, decoded into signed distance, colour, semantics and features, and volume-rendered.

grids: feature grids (tri-planes or dense volumes) at K scales; fusion: the paper's attention fusion;
decoders: the heads and the SDF-to-density rule; rays and render: ray sampling and compositing (pure);
losses: the colour, semantic, depth and feature terms; field: the module that joins them; bounds: scene bounds.
"""
