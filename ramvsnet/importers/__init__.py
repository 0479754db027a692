"""Importers: foreign data (COLMAP models, cascade-stereo checkpoints) as scene folders and weights."""
