"""maeselect's benchmark tools: one package, one entry point (``python -m bench``).

Each tool is a module with ``main(argv: list[str] | None = None) -> int``; ``python -m bench`` lists
them and ``python -m bench <tool> [args]`` runs one. Run from the repository root, so that both
``bench`` and ``maeselect`` import. The repository's folders are in :mod:`bench.paths`.

Importing this package imports nothing heavy (no torch, no MuJoCo): the listing stays instant.
"""
