#!/usr/bin/env bash
# Installs sidestep into a scratch prefix and builds and runs examples/consumer against it:
# proves find_package(sidestep) + sidestep::sidestep work for a downstream project.
set -euo pipefail
source_dir=$1
build_dir=$2
prefix="$build_dir/_consumer/prefix"
rm -rf "$build_dir/_consumer"
cmake --install "$build_dir" --prefix "$prefix" >/dev/null
cmake -S "$source_dir/examples/consumer" -B "$build_dir/_consumer/build" -G Ninja \
  -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$prefix" >/dev/null
cmake --build "$build_dir/_consumer/build" >/dev/null
"$build_dir/_consumer/build/consumer"
