"""Evaluation targets for ``python -m romo_blender eval TARGET``, one module each.

Each module has ``HELP``, ``add_arguments(parser)`` and ``run(args) -> dict``;
the returned metrics are printed as a table, or as one JSON object with ``--json``.
"""
