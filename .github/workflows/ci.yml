name: ci
on:
  push:
  pull_request:
  schedule:
    - cron: "0 3 * * *"   # nightly: the slow suite too
jobs:
  test:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: CPU torch, then the package
        run: |
          python -m venv .venv
          .venv/bin/pip install torch --index-url https://download.pytorch.org/whl/cpu
          .venv/bin/pip install -e ".[dev]"
          touch .venv/.installed
      - name: Same script as local CI
        run: bash .ci/run
      - name: Slow suite (nightly)
        if: github.event_name == 'schedule'
        run: make test-slow
