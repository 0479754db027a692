"""Inference over scene folders: run folders (CONTRACTS.md) and the runner that writes them."""
