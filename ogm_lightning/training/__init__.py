"""Training: the LightningModule (:class:`~ogm_lightning.training.task.OGMTask`), its head
configuration, the non-finite guard, random state and checkpoints; its test and validation
metrics come from :mod:`ogm_lightning.evaluation`.

Imports ``evaluation``, ``models``, ``losses``, ``metrics`` and ``report``; never ``cli``. The
data reach the task as batches through the trainer.
"""
