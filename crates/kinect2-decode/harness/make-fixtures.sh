#!/bin/sh
# Builds the harness against the installed libfreenect2 and its source tree,
# regenerates the fixtures of tests/equivalence.rs, and prints libfreenect2's
# CPU depth processor's time per frame on the same packets.
#
#   LIBFREENECT2_SRC=/path/to/libfreenect2 crates/kinect2-decode/harness/make-fixtures.sh
#
# Needs g++, pkg-config finding freenect2 (installed from that source tree),
# and zstd. See README.md.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
src=${LIBFREENECT2_SRC:?set LIBFREENECT2_SRC to the libfreenect2 source tree}
fixtures="$here/../tests/fixtures"
bin=${TMPDIR:-/tmp}/pcs-kinect2-harness
# No FMA contraction and no -march: the generator's double arithmetic must
# round as the Rust side's does.
g++ -O2 -std=c++14 -ffp-contract=off "$here/harness.cpp" -o "$bin" \
    -I"$src/include/internal" $(pkg-config --cflags --libs freenect2)
mkdir -p "$fixtures"
make() { # NAME SEED [OPTIONS]
    name=$1
    seed=$2
    shift 2
    "$bin" "$seed" "$fixtures/$name.raw" "$@"
    zstd -q -19 -f --rm "$fixtures/$name.raw" -o "$fixtures/$name.zst"
}
make seed-1 1
make seed-2 2
make seed-3 3
make seed-4-no-filters 4 --no-filters
ls -l "$fixtures"
"$bin" 1 /dev/null --time "${FRAMES:-50}"

# The colour side (README.md, "Colour fixtures"): registration on seeds 1-3,
# the test JPEG and TurboJPEG's decoding of some of its rows, and the time
# TurboJPEG and Registration::apply take here.
colour_bin=${TMPDIR:-/tmp}/pcs-kinect2-colour-harness
g++ -O2 -std=c++14 -ffp-contract=off "$here/colour.cpp" -o "$colour_bin" \
    $(pkg-config --cflags --libs freenect2) -lturbojpeg -ljpeg
for seed in 1 2 3; do
    "$colour_bin" registration "$seed" "$fixtures/registration-$seed.raw"
    zstd -q -19 -f --rm "$fixtures/registration-$seed.raw" -o "$fixtures/registration-$seed.zst"
done
"$colour_bin" scene-jpeg "$fixtures/colour-scene.jpg" 92
"$colour_bin" turbo-rows "$fixtures/colour-scene.jpg" "$fixtures/colour-scene-turbo-rows.raw"
zstd -q -19 -f --rm "$fixtures/colour-scene-turbo-rows.raw" -o "$fixtures/colour-scene-turbo-rows.zst"
"$colour_bin" restart-jpeg "$fixtures/restart-96x48.jpg" "$fixtures/restart-96x48.bgr"
ls -l "$fixtures"/registration-* "$fixtures"/colour-scene* "$fixtures"/restart-*
"$colour_bin" time "$fixtures/colour-scene.jpg" "${FRAMES:-50}"
