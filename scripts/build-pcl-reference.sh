#!/usr/bin/env bash
# Build the PCL reference pipeline (../shared/bench/pcl/src/pcl_pipeline_bench.cpp) into
# target/pcl-reference/, so `legi-bench perception` can time the same frame through PCL in the
# same run. The C++ source stays in ../shared; nothing fetched or built here is committed.
#
# Installs Debian's libpcl-dev (PCL 1.13.0 on bookworm) with apt-get when it is missing, then
# compiles with the same plain g++ line as ../shared/bench/pcl/build.sh (Debian's PCLConfig.cmake
# fails inside VTK's CMake config, and -march=native must stay off so Eigen's alignment matches the
# system PCL).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
src="${LEGI_SHARED:-$repo/../shared}/bench/pcl/src/pcl_pipeline_bench.cpp"
out="$repo/target/pcl-reference"

if [[ ! -f "$src" ]]; then
  echo "error: PCL reference source not found at $src (set LEGI_SHARED to the shared folder)" >&2
  exit 1
fi

if [[ ! -d /usr/include/pcl-1.13 ]]; then
  sudo_cmd=""
  if [[ "$(id -u)" != 0 ]]; then sudo_cmd="sudo"; fi
  $sudo_cmd apt-get update
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y --no-install-recommends libpcl-dev g++
fi

mkdir -p "$out"
CXX="${CXX:-g++}"
CXXFLAGS="${CXXFLAGS:--O2 -std=c++17 -DNDEBUG}"
INC="-I/usr/include/pcl-1.13 -I/usr/include/eigen3"
LIBS="-lpcl_segmentation -lpcl_features -lpcl_filters -lpcl_sample_consensus -lpcl_search -lpcl_kdtree -lpcl_octree -lpcl_io -lpcl_common -lflann_cpp -llz4"
# shellcheck disable=SC2086
$CXX $CXXFLAGS $INC "$src" -o "$out/pcl_pipeline_bench" $LIBS
echo "built: $out/pcl_pipeline_bench"
