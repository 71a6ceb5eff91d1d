"""LightningModules: training logic (loss, metrics, optimisers, logging) around plain networks."""
