#!/usr/bin/env bash
# Builds the documentation site (mkdocs.yml, docs/) into site/ with warnings as errors (sets up
# .venv first when it is missing; the dev extra has the docs tools). Extra args go to mkdocs build.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || bash scripts/install.sh
# Material for MkDocs prints a banner about MkDocs 2.0 on every build; it is not about this site.
export NO_MKDOCS_2_WARNING=1
exec .venv/bin/python -m mkdocs build --strict --site-dir site "$@"
