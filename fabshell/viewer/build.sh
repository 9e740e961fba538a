#!/usr/bin/env bash
# Rebuild fabshell-viewer.js (committed; fabshell needs no node to run) from
# src/viewer.js and three.js, pinned in package.json: one minified classic
# script, with three.js' licence. Needs node and npm (the npm registry).
set -euo pipefail
cd "$(dirname "$0")"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp package.json "$work/"
cp -r src "$work/"
(cd "$work" && npm install --silent --no-audit --no-fund >/dev/null)
"$work/node_modules/.bin/esbuild" "$work/src/viewer.js" --bundle --minify --format=iife \
  --target=es2020 --legal-comments=none --outfile="$work/bundle.js" --log-level=warning
{
  echo "/* fabshell-viewer.js: fabshell's 3D view, built by build.sh from src/viewer.js"
  echo "   with three.js $(node -p "require('$work/node_modules/three/package.json').version")"
  echo "   (https://threejs.org, MIT licence: LICENSE-three.txt). */"
  cat "$work/bundle.js"
} > fabshell-viewer.js
cp "$work/node_modules/three/LICENSE" LICENSE-three.txt
echo "fabshell-viewer.js: $(wc -c < fabshell-viewer.js) bytes"
