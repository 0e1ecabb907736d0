# `pre-commit install` once (pre-commit is in the dev extra); the hooks then run on each commit.
# The same checks as `make lint`: ruff (pinned to the version in .venv) and mypy from the venv.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8  # keep equal to `.venv/bin/ruff --version`
    hooks:
      - id: ruff-check
        args: [--fix]
        files: ^(src|tests|benchmarks|experiments)/
      - id: ruff-format
        files: ^(src|tests|benchmarks|experiments)/
  - repo: local
    hooks:
      - id: mypy
        name: mypy
        # As in the Makefile's lint target: plain mypy, whose files and flags are in pyproject.toml.
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        files: ^(src/fwflock/.*\.py|pyproject\.toml)$
