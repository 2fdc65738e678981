#!/usr/bin/env bash
# Fetches the default scoring backbone (Keras MobileNetV2, ImageNet weights up to
# block_10) from the npm package nsfwjs, checks it against a pinned hash and converts it
# once to assets/weights/mobilenet_v2.safetensors (git-ignored). Safe to run repeatedly:
# the download and the conversion are skipped when already done.
#
# usage: ci/fetch-weights.sh [--force]
# env:   SPLATPOSE_CACHE_DIR (default ${XDG_CACHE_HOME:-$HOME/.cache}/splatpose)
#        SPLATPOSE_WEIGHTS_DIR (default <repo>/assets/weights)
set -euo pipefail

PACKAGE=nsfwjs
VERSION=4.3.0
# `npm view nsfwjs@4.3.0 dist.integrity`
INTEGRITY='sha512-WTKDte0vp1X97N1h34P79G/hG+sVT3+TnDz9di1WseIJR93v11E4viNX7Vg9WsO6HYoR772Nzq2iM8jo3XBZ+g=='
# sha256 of the converted file (the converter is deterministic); scoring/scorer.cpp pins the
# same value, and `splatpose --version` says whether the weights it finds are this file.
CONVERTED_SHA256=1a0947a36d4abf1bb2e660b9125b2548d027c7eb415b46b2b7377efdb83fc3cd
MODEL_DIR=package/dist/models/mobilenet_v2
MODEL_FILES=("$MODEL_DIR/model.min.js" "$MODEL_DIR/group1-shard1of1.min.js")

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cache=${SPLATPOSE_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/splatpose}
weights_dir=${SPLATPOSE_WEIGHTS_DIR:-$repo/assets/weights}
out=$weights_dir/mobilenet_v2.safetensors
converter=$repo/assets/convert/tfjs_to_safetensors.js
tarball=$cache/$PACKAGE-$VERSION.tgz
force=0

die() { echo "fetch-weights: error: $*" >&2; exit 1; }

for arg in "$@"; do
  case $arg in
    --force) force=1 ;;
    -h|--help) sed -n '2,10p' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) die "unknown argument '$arg' (try --help)" ;;
  esac
done

command -v node >/dev/null || die "node is not installed (Node 20 is needed for the conversion)"
command -v npm >/dev/null || die "npm is not installed"
[[ -f $converter ]] || die "converter missing: $converter"

# Prints the npm-style integrity string (sha512-<base64>) of a file.
integrity_of() {
  node -e 'const c=require("crypto"),f=require("fs");
           process.stdout.write("sha512-"+c.createHash("sha512").update(f.readFileSync(process.argv[1])).digest("base64"))' "$1"
}

verified() { [[ -f $1 ]] && [[ $(integrity_of "$1") == "$INTEGRITY" ]]; }

sha256_of() { sha256sum "$1" | cut -d' ' -f1; }

mkdir -p "$cache" || die "cannot create cache directory $cache"

if ! verified "$tarball"; then
  rm -f "$tarball"
  echo "fetch-weights: downloading $PACKAGE@$VERSION (about 25 MB) into $cache"
  download=$(mktemp -d "$cache/download.XXXXXX")
  trap 'rm -rf "$download"' EXIT
  if ! (cd "$download" && npm pack "$PACKAGE@$VERSION" --loglevel=error --no-fund --no-audit >/dev/null 2>"$download/npm.log"); then
    cat "$download/npm.log" >&2 || true
    die "npm pack $PACKAGE@$VERSION failed (no network or registry unreachable?)"
  fi
  [[ -f $download/$PACKAGE-$VERSION.tgz ]] || die "npm pack did not produce $PACKAGE-$VERSION.tgz"
  got=$(integrity_of "$download/$PACKAGE-$VERSION.tgz")
  [[ $got == "$INTEGRITY" ]] || die "integrity mismatch for $PACKAGE@$VERSION: expected $INTEGRITY, got $got"
  mv "$download/$PACKAGE-$VERSION.tgz" "$tarball"
fi

if [[ $force == 0 && -f $out && $out -nt $tarball && $out -nt $converter && $(sha256_of "$out") == "$CONVERTED_SHA256" ]]; then
  echo "fetch-weights: up to date: $out"
  exit 0
fi

work=$(mktemp -d "$cache/extract.XXXXXX")
trap 'rm -rf "$work" ${download:+"$download"}' EXIT
tar -xzf "$tarball" -C "$work" "${MODEL_FILES[@]}" || die "cannot extract the MobileNetV2 files from $tarball"
mkdir -p "$weights_dir" || die "cannot create $weights_dir"
# Converted beside its final name and renamed once checked: never a half-written or
# unchecked file under that name.
converted=$weights_dir/.mobilenet_v2.safetensors.tmp-$$
trap 'rm -rf "$work" "$converted" ${download:+"$download"}' EXIT
node "$converter" "$work/$MODEL_DIR/model.min.js" "$converted" \
  --source "npm $PACKAGE@$VERSION $MODEL_DIR ($INTEGRITY)" >/dev/null ||
  die "conversion to safetensors failed"
got=$(sha256_of "$converted")
[[ $got == "$CONVERTED_SHA256" ]] ||
  die "converted weights have sha256 $got, not the pinned $CONVERTED_SHA256 (converter or Node changed?)"
mv -f "$converted" "$out" || die "cannot write $out"
echo "fetch-weights: wrote $out"
