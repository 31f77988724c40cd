# pre-commit install  # once; then every commit is linted, formatted and checked like CI does
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check (lint, one import style)
        entry: ruff check --fix
        language: python
        additional_dependencies: ["ruff>=0.17,<0.18"]
        types_or: [python, jupyter]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: python
        additional_dependencies: ["ruff>=0.17,<0.18"]
        types_or: [python, jupyter]
      - id: nbstripout
        name: strip notebook outputs
        entry: nbstripout
        language: python
        additional_dependencies: ["nbstripout>=0.7"]
        files: ^notebooks/.*\.ipynb$
      - id: notebook-layout
        name: notebooks follow the course layout
        entry: python -m pytest -q -p no:cacheprovider tests/test_notebooks_clean.py
        language: system
        pass_filenames: false
        files: ^notebooks/.*\.ipynb$
