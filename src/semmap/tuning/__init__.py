"""Real-time tuning (the first paper's section 5): choose the segmenter width w, rescale r, crop c, keyframe skip s
and CRF iterations I so that the semantic map is as accurate and dense as this machine allows in real time.

space      the parameters and how they are sampled
density    the density model r^2 c^2 / s and its check against the single-view map's point counts
accuracy   the accuracy model: mean overall / per-class accuracy per (w, I) with standard errors; conditional MI
polynomial least squares on the basis x^i y^j
timing     the network and CRF timing models and the real-time filter
pareto     the Pareto front of accuracy against density
measure    sampling: accuracy, timing and density measured through build_maps / score_maps
"""
