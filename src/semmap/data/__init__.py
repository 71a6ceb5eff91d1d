"""Datasets yielding RGBDFrame records, training transforms and the LightningDataModule."""
