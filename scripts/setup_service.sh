#!/usr/bin/env bash
# Set up the results service's extras (run by scripts/setup.sh; idempotent, quiet when all is there):
#  - the front-end libraries (three.js, swagger-ui-dist) from npm: `npm ci` of web/package-lock.json
#    into web/node_modules (gitignored), served locally by the app — pages never use a CDN;
#  - Debian's chromium for the service's browser tests, installed when missing and running as root
#    (without it those tests skip and say why).
set -euo pipefail
cd "$(dirname "$0")/.."

is_root_with_apt() { [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; }
APT_UPDATED=0
apt_install() {
  if [ "$APT_UPDATED" = 0 ]; then
    apt-get update -qq >/dev/null
    APT_UPDATED=1
  fi
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

# npm (Node.js) for the front-end libraries
if ! command -v npm >/dev/null 2>&1; then
  if is_root_with_apt; then
    echo "setup: installing Debian packages: nodejs npm"
    apt_install nodejs npm
  else
    echo "setup: error: npm is missing; install Node.js and npm, then rerun" >&2
    exit 1
  fi
fi

# front-end libraries, reinstalled only when the lock file changed
STAMP=web/node_modules/.sdfrecon-installed
want=$(sha256sum web/package-lock.json | cut -d' ' -f1)
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$want" ]; then
  echo "setup: installing front-end libraries (npm ci in web/)"
  (cd web && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error >/dev/null)
  echo "$want" > "$STAMP"
fi

# chromium for the browser tests
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  if is_root_with_apt; then
    echo "setup: installing Debian package: chromium (browser tests of the results service)"
    apt_install chromium fonts-liberation || \
      echo "setup: warning: could not install chromium; the service's browser tests will skip" >&2
  else
    echo "setup: warning: chromium is missing (apt-get install chromium); the service's browser tests will skip" >&2
  fi
fi
