#!/usr/bin/env bash
# Fuzz every reader of untrusted input (issue 16): bench/fuzz/run.sh [SECONDS_PER_TARGET] [TARGET...]
#
# Default 30 s per target: a quick check before a commit that touches a reader. The issue's
# long runs are 600 s per target (bench/fuzz/run.sh 600). Needs the nightly toolchain and
# cargo-fuzz (`cargo install cargo-fuzz`). Seeds: small valid files written by the test
# suite's generators are not needed; libFuzzer starts from empty inputs and the per-target
# dictionaries below give it the format keywords. Crashes land in fuzz/artifacts/<target>/ and
# the script exits non-zero; turn each into a regression test (crates/*/tests/).
# SAM_FUZZ=1 adds the SAM checkpoint target (builds candle: 28 min cold here, 2 busy cores).
set -euo pipefail
cd "$(dirname "$0")/../../fuzz"
secs=${1:-30}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(tiff nrrd nifti raw slices mesh toml_configs lab_csv)
    [ "${SAM_FUZZ:-0}" = 1 ] && targets+=(sam_checkpoint)
fi
mkdir -p dict
printf '"NRRD0004"\n"type:"\n"dimension:"\n"sizes:"\n"spacings:"\n"encoding:"\n"raw"\n"gzip"\n"ascii"\n"endian:"\n"big"\n"kinds:"\n"space directions:"\n"uint16"\n"float"\n"data file:"\n' > dict/nrrd.dict
printf '"ImageJ="\n"spacing="\n"unit="\n"micron"\n"images="\n"slices="\n"II*\\x00"\n"MM\\x00*"\n' > dict/tiff.dict
printf '"solid"\n"facet normal"\n"outer loop"\n"vertex"\n"endloop"\n"endfacet"\n"endsolid"\n"ply"\n"format ascii 1.0"\n"format binary_little_endian 1.0"\n"element vertex"\n"element face"\n"property float x"\n"property list uchar int vertex_indices"\n"end_header"\n"v "\n"f "\n' > dict/mesh.dict
printf '"[input]"\n"[segment]"\n"[crush]"\n"[select]"\n"n_blocks"\n"density_kg_m3"\n"bond_section"\n"= "\n"1e308"\n"nan"\n"inf"\n' > dict/toml_configs.dict
status=0
for t in "${targets[@]}"; do
    dict=()
    [ -f "dict/$t.dict" ] && dict=(-dict="dict/$t.dict")
    mkdir -p "corpus/$t"
    # The SAM target pulls in candle: its own feature and target folder, so that switching
    # between it and the others does not rebuild the workspace each time.
    features=()
    [ "$t" = sam_checkpoint ] && features=(--features sam --target-dir target-sam)
    echo "== $t: ${secs} s"
    # rss_limit 2 GB: an allocation beyond it is a crash (the readers' budget is 256 MiB).
    if ! cargo +nightly fuzz run "${features[@]}" "$t" "corpus/$t" -- \
        -max_total_time="$secs" -rss_limit_mb=2048 -max_len=65536 -timeout=20 "${dict[@]}" \
        2>&1 | tail -n 4; then
        status=1
    fi
done
exit $status
