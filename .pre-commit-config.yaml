# `pre-commit install` once; the same checks run in `make lint` and CI (.ci/run).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy (strict on mrta.sim, the cores and mrta.wire; pyproject's [tool.mypy])
        entry: .venv/bin/python .ci/mypy
        language: system
        types: [python]
        pass_filenames: false  # the whole package: a change in one module can break its importers
