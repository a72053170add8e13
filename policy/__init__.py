"""Behaviour-cloning policies from dataset snapshots (torch; no database, no Celery).

Plain functions a notebook can call:

- ``policy.snapshot``: ``write_snapshot``, ``load_snapshot`` (NumPy and OpenCV only, no torch);
- ``policy.preprocess.Preprocess``: the one frame → input function, saved with each checkpoint;
- ``policy.augment.Augment``: per-sample, batched augmentations (flip mirrors the action);
- ``policy.models.build_model``: ``paper``, ``resnet18``, ``spatial``, ``knn``;
- ``policy.train.train``: resumable training into a checkpoint folder;
- ``policy.runtime.load_policy``: ``LoadedPolicy.predict(frame) -> (10,)`` for the robot;
- ``policy.metrics.evaluate``: BC-MSE against random actions, angles, gripper F1, bootstrap CIs;
- ``policy.cli.cli``: the ``policy`` click group (train, eval).

Example::

    >>> from policy.snapshot import load_snapshot          # doctest: +SKIP
    >>> from policy.train import TrainConfig, train        # doctest: +SKIP
    >>> train(TrainConfig(steps=2000), load_snapshot("snapshots/push"), "runs/push")  # doctest: +SKIP
"""
