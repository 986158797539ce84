# Sourced by compare/*/run.sh with `here` set to the script's folder: creates "$here/.venv"
# (python3 -m venv, or $PYTHON) with the folder's pinned requirements.txt on first use and
# again whenever requirements.txt changes; sets `venv`.
venv="$here/.venv"
if [ ! -x "$venv/bin/python" ]; then
    "${PYTHON:-python3}" -m venv "$venv"
fi
stamp="$venv/.requirements.sha"
want="$(sha256sum "$here/requirements.txt" | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt"
    echo "$want" > "$stamp"
fi
