"""Datasets: scene folders (``scene_folder``), DTU's training layout (``dtu_training``), resize/crop with exact
intrinsics (``transforms``), the torch dataset and collation (``dataset``) and the batch type (``batch``).

Import from the submodules (``from ramvsnet.data.dataset import MVSDataset``); this package imports nothing so
that importing :mod:`ramvsnet.data.batch` stays cheap.
"""
