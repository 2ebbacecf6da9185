#!/usr/bin/env bash
# Create or refresh the project's venv (.venv, or $LOADSHARE_VENV) on a Debian/Ubuntu machine:
# Debian's libraries that open3d needs and a C compiler, then the pinned Python dependencies of
# requirements.txt, then cloud_filter's C kernels built in place (the source tree is what runs).
# Re-running is cheap: pip runs again only when requirements.txt changed, the C only when edited.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${LOADSHARE_VENV:-$root/.venv}

missing=()
python_h=$(python3 -c 'import os, sysconfig; print(os.path.join(sysconfig.get_paths()["include"], "Python.h"))')
for pkg in libusb-1.0-0 libgl1 libgomp1 gcc libc6-dev $([ -f "$python_h" ] || echo python3-dev); do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
fi

[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
stamp="$venv/.loadshare-requirements.sha256"
want=$(sha256sum "$root/requirements.txt" | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
  echo "installing Python dependencies into $venv (about a minute)"
  # (pip's notes about absent local index folders of the machine are noise here)
  "$venv/bin/python" -m pip install -q --upgrade pip 2> >(grep -v "^WARNING: Location" >&2)
  "$venv/bin/python" -m pip install -q -r "$root/requirements.txt" 2> >(grep -v "^WARNING: Location" >&2)
  echo "$want" > "$stamp"
fi

# the C kernels of cloud_filter's chain (setup.py's ext_modules; colcon builds them too)
(cd "$root" && "$venv/bin/python" setup.py -q build_ext --inplace --build-temp "$venv/.loadshare-build" \
  --build-lib "$venv/.loadshare-build" >/dev/null)
