"""Precompute: the AVD reader/writer, synthetic data, features and bundles for aodjax."""
