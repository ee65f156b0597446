#!/usr/bin/env bash
# Usage: tools/install_ament_layout.sh PREFIX PYTHON
#
# Installs the ament layout of the package wmm_control into PREFIX, for an editable
# (`pip install -e .`) install, which installs no data files:
#   PREFIX/share/ament_index/resource_index/packages/wmm_control   (package marker)
#   PREFIX/share/wmm_control/{package.xml,config,models}           (symlinks into this repo)
#   PREFIX/lib/wmm_control/<exe>                                   (one per scripts/<exe>)
# Each lib/wmm_control/<exe> is scripts/<exe> with its shebang set to PYTHON, so that
# `AMENT_PREFIX_PATH=PREFIX ros2 run wmm_control <exe>` starts it with that interpreter.
# PYTHON is used as given, made absolute but not resolved: a venv's bin/python is a symlink.
# Running it again replaces what it installed before.
set -euo pipefail

if [ $# -ne 2 ]; then
    echo "usage: $0 PREFIX PYTHON" >&2
    exit 2
fi
prefix=$1
python=$2
[[ $python == /* ]] || python=$PWD/$python
if [ ! -x "$python" ]; then
    echo "$0: PYTHON is not an executable file: $python" >&2
    exit 2
fi

package=wmm_control
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
share=$prefix/share/$package
lib=$prefix/lib/$package

mkdir -p "$prefix/share/ament_index/resource_index/packages" "$share" "$lib"
ln -sfn "$repo/resource/$package" "$prefix/share/ament_index/resource_index/packages/$package"
ln -sfn "$repo/package.xml" "$share/package.xml"
rm -rf "$share/config" "$share/models"
ln -s "$repo/config" "$share/config"
ln -s "$repo/wmm_sim/models" "$share/models"

for script in "$repo"/scripts/*; do
    exe=$lib/$(basename "$script")
    { printf '#!%s\n' "$python"; tail -n +2 "$script"; } > "$exe.tmp"
    chmod 755 "$exe.tmp"
    mv -f "$exe.tmp" "$exe"
done
