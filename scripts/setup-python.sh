#!/usr/bin/env bash
# Creates .venv with the pinned Python packages the tests need and the armrt Python package (python/), editable
# (idempotent; quick when up to date).
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  if ! "$python" -m venv .venv; then
    rm -rf .venv
    echo "setup-python.sh: '$python -m venv' failed; on Debian/Ubuntu install it with: apt-get install python3-venv" >&2
    exit 1
  fi
fi
# One install at a time: parallel tests may start plants through scripts/plants/mujoco-plant, which runs this.
exec 9>>.venv/.armrt-setup.lock
flock 9
pip=(.venv/bin/pip install --quiet --disable-pip-version-check)
stamp=.venv/.armrt-requirements
package_stamp=.venv/.armrt-package
if ! cmp -s scripts/requirements.txt "$stamp" 2>/dev/null; then
  "${pip[@]}" -r scripts/requirements.txt
  cp scripts/requirements.txt "$stamp"
  rm -f "$package_stamp"
fi
# Editable, so an edit of python/armrt is live at once; any change under python/ (its pyproject.toml above all)
# reinstalls it. Its dependencies are the pinned ones above, and setuptools from them builds it.
digest=$(find python -type f ! -path '*/__pycache__/*' ! -path '*.egg-info/*' ! -path 'python/build/*' -print0 |
  LC_ALL=C sort -z | xargs -0 sha256sum | sha256sum)
if [ "$digest" != "$(cat "$package_stamp" 2>/dev/null)" ]; then
  "${pip[@]}" --no-deps --no-build-isolation -e python
  echo "$digest" > "$package_stamp"
fi
