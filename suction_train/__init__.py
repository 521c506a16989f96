"""SGPA-Net and FRE-Net: models, presets, the shard loader, trainers and the two-step detector."""
