#!/bin/sh
# Runs on the Pi as root (`sudo -n sh pi-install.sh ACTION`), from the staging directory that
# deploy/deploy.py copied over. Every change it makes is announced as "changed: WHAT" or
# "unchanged: WHAT" on stdout; errors are one line "deploy: error: ..." on stderr.
#
# ACTION install   check the Pi, install the venv, config, unit and keys; restart if anything
#                  changed; print the daemon's public key between ---daemon.key--- markers
# ACTION keys      allow the staged host.key, restart if it was new, print the daemon's key
# ACTION restart   restart the service (it reads its config only at start: after
#                  g2p calibrate or g2p bringup wrote it)
# ACTION remove    stop and remove the service and the venvs (PURGE=1: the journal, keys
#                  and config too)
#
# Settings (environment, set by deploy.py): PREFIX ETC STATE UNIT_DIR SERVICE_USER BUILD_ID
# FORCE_CONFIG DEV_ROOT PI_PYTHON PURGE LAPTOP, and SYSTEMCTL / JOURNALCTL (a stand-in Pi's shims).
set -eu

ACTION=${1:?action}
STAGE=$(cd "$(dirname "$0")" && pwd)
PREFIX=${PREFIX:-/opt/g2p}
ETC=${ETC:-/etc/g2p}
STATE=${STATE:-/var/lib/g2p}
UNIT_DIR=${UNIT_DIR:-/etc/systemd/system}
SERVICE_USER=${SERVICE_USER:-g2p}
DEV_ROOT=${DEV_ROOT:-/dev}
PI_PYTHON=${PI_PYTHON:-python3}
SYSTEMCTL=${SYSTEMCTL:-systemctl}
JOURNALCTL=${JOURNALCTL:-journalctl}
UNIT=g2p-pi.service
CONFIG=$ETC/rig.toml
KEYS=$STATE/keys
RESTART=0

fail() { echo "deploy: error: $*" >&2; exit 2; }
changed() { echo "changed: $*"; RESTART=1; }
unchanged() { echo "unchanged: $*"; }
as_user() { if [ "$SERVICE_USER" = root ]; then "$@"; else runuser -u "$SERVICE_USER" -- "$@"; fi; }

check_pi() {
    version=$("$PI_PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null) \
        || fail "no Python 3 on the Pi ($PI_PYTHON): install it with sudo apt-get install python3-venv"
    major=${version%%.*}; minor=${version#*.}
    if [ "$major" -lt 3 ] || { [ "$major" -eq 3 ] && [ "$minor" -lt 11 ]; }; then
        fail "Python on the Pi is $version, need 3.11 or newer: use Raspberry Pi OS Bookworm (64-bit)"
    fi
    "$PI_PYTHON" -c 'import venv, ensurepip' 2>/dev/null \
        || fail "Python on the Pi has no venv module: sudo apt-get install python3-venv"
    [ -e "$DEV_ROOT/spidev0.0" ] && [ -e "$DEV_ROOT/spidev0.1" ] || fail "SPI is disabled on the Pi" \
        "(no $DEV_ROOT/spidev0.0 and spidev0.1): add dtparam=spi=on to /boot/firmware/config.txt and reboot"
    [ -e "$DEV_ROOT/i2c-1" ] || fail "I2C is disabled on the Pi (no $DEV_ROOT/i2c-1): add" \
        "dtparam=i2c_arm=on and dtparam=i2c_arm_baudrate=400000 to /boot/firmware/config.txt and reboot"
    echo "checked: Python $version, SPI and I2C present"
}

ensure_user() {
    if id "$SERVICE_USER" >/dev/null 2>&1; then
        unchanged "user $SERVICE_USER"
    else
        useradd --system --home-dir "$STATE" --no-create-home --shell /usr/sbin/nologin "$SERVICE_USER"
        changed "user $SERVICE_USER created"
    fi
    [ "$SERVICE_USER" = root ] && return
    for group in gpio spi i2c; do
        if ! getent group "$group" >/dev/null; then
            echo "note: no group $group on this system (not a Raspberry Pi OS image?)"
        elif ! id -nG "$SERVICE_USER" | tr ' ' '\n' | grep -qx "$group"; then
            usermod -aG "$group" "$SERVICE_USER"
            changed "user $SERVICE_USER added to group $group"
        fi
    done
}

ensure_dirs() {
    mkdir -p "$PREFIX" "$ETC" "$STATE/journal"
    chown "$SERVICE_USER" "$ETC" "$STATE" "$STATE/journal"
    chmod 0750 "$ETC" "$STATE"
}

install_venv() {
    venv=$PREFIX/venv-$BUILD_ID
    if [ -f "$venv/.complete" ]; then
        unchanged "venv $venv"
    else
        rm -rf "$venv"
        "$PI_PYTHON" -m venv "$venv" || fail "could not create the venv $venv"
        wheel=$(ls "$STAGE"/g2p_rig-*.whl)
        if [ -d "$STAGE/wheelhouse" ]; then
            set -- --no-index --find-links "$STAGE/wheelhouse"
        else
            set --
        fi
        if ! "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$@" \
                -c "$STAGE/constraints.txt" "$wheel[pi]" >"$STAGE/pip.log" 2>&1; then
            rm -rf "$venv"
            fail "pip could not install the daemon on the Pi ($(grep -m1 -i 'error' "$STAGE/pip.log"));" \
                "the running daemon was left as it was"
        fi
        touch "$venv/.complete"
        changed "venv $venv"
    fi
    if [ "$(readlink "$PREFIX/current" 2>/dev/null)" != "$venv" ]; then
        ln -sfn "$venv" "$PREFIX/current.new" && mv -T "$PREFIX/current.new" "$PREFIX/current"
        changed "current -> $venv"
    fi
}

prune_venvs() {  # after the restart: the old daemon ran from its venv until then
    current=$(readlink "$PREFIX/current")
    for old in "$PREFIX"/venv-*; do
        [ "$old" = "$current" ] || { rm -rf "$old"; echo "removed: $old"; }
    done
}

install_config() {
    if [ ! -f "$CONFIG" ]; then
        install -m 0640 -o "$SERVICE_USER" "$STAGE/rig.toml" "$CONFIG"
        changed "config $CONFIG"
    elif cmp -s "$STAGE/rig.toml" "$CONFIG"; then
        unchanged "config $CONFIG"
    elif [ "${FORCE_CONFIG:-0}" = 1 ]; then
        backup=$CONFIG.bak-$(date +%Y%m%dT%H%M%S)
        cp -p "$CONFIG" "$backup"
        install -m 0640 -o "$SERVICE_USER" "$STAGE/rig.toml" "$CONFIG"
        changed "config $CONFIG (the old one is $backup)"
    else
        unchanged "config $CONFIG (kept: it differs from the one given; FORCE_CONFIG=1 replaces it)"
    fi
    "$PREFIX/current/bin/python" -c 'import sys, tomllib; tomllib.load(open(sys.argv[1], "rb"))' \
        "$CONFIG" 2>/dev/null || fail "the config on the Pi ($CONFIG) is not valid TOML: fix it or" \
        "deploy with FORCE_CONFIG=1"
}

install_unit() {
    sed -e "s#@PREFIX@#$PREFIX#g" -e "s#@STATE@#$STATE#g" -e "s#@ETC@#$ETC#g" \
        -e "s#@CONFIG@#$CONFIG#g" -e "s#@USER@#$SERVICE_USER#g" "$STAGE/g2p-pi.service.in" \
        >"$STAGE/$UNIT"
    if cmp -s "$STAGE/$UNIT" "$UNIT_DIR/$UNIT"; then
        unchanged "unit $UNIT_DIR/$UNIT"
    else
        mkdir -p "$UNIT_DIR"
        install -m 0644 "$STAGE/$UNIT" "$UNIT_DIR/$UNIT"
        $SYSTEMCTL daemon-reload
        changed "unit $UNIT_DIR/$UNIT"
    fi
    if $SYSTEMCTL is-enabled --quiet "$UNIT" 2>/dev/null; then
        unchanged "enabled $UNIT"
    else
        $SYSTEMCTL enable --quiet "$UNIT"
        echo "changed: enabled $UNIT"
    fi
}

ensure_keys() {
    if [ -f "$KEYS/daemon.key_secret" ]; then
        unchanged "daemon keypair $KEYS"
    else
        mkdir -p "$KEYS" && chown "$SERVICE_USER" "$KEYS" && chmod 0700 "$KEYS"
        as_user "$PREFIX/current/bin/g2p-pi" keys init --keys "$KEYS" >/dev/null
        changed "daemon keypair $KEYS (its secret stays on the Pi)"
    fi
    for known in "$KEYS"/authorized/*.key; do
        if [ -f "$known" ] && cmp -s "$known" "$STAGE/host.key"; then
            unchanged "host key allowed as $known"
            return
        fi
    done
    incoming=$STATE/${LAPTOP:-host}.key  # the allow-list entry is named after the laptop
    cp "$STAGE/host.key" "$incoming" && chown "$SERVICE_USER" "$incoming"
    as_user "$PREFIX/current/bin/g2p-pi" keys allow --keys "$KEYS" "$incoming" >/dev/null
    rm -f "$incoming"
    changed "host key added to $KEYS/authorized"
}

restart_if_needed() {
    if [ "$RESTART" = 0 ] && $SYSTEMCTL is-active --quiet "$UNIT"; then
        unchanged "service $UNIT running"
        return
    fi
    if ! $SYSTEMCTL restart "$UNIT"; then
        echo "deploy: error: $UNIT failed to start; its last journal lines:" >&2
        $JOURNALCTL -u "$UNIT" -n 15 --no-pager >&2 || true
        exit 3
    fi
    echo "changed: service $UNIT restarted"
}

print_daemon_key() {
    echo "---daemon.key---"
    cat "$KEYS/daemon.key"
    echo "---end---"
    if [ -f "$STATE/selftest.txt" ]; then
        echo "---selftest---"
        cat "$STATE/selftest.txt"
        echo "---end---"
    fi
}

case $ACTION in
    install)
        check_pi
        ensure_user
        ensure_dirs
        install_venv
        install_config
        ensure_keys
        install_unit
        restart_if_needed
        prune_venvs
        print_daemon_key
        ;;
    keys)
        [ -x "$PREFIX/current/bin/g2p-pi" ] || fail "the daemon is not installed on this Pi: run make deploy first"
        ensure_keys
        [ "$RESTART" = 1 ] && $SYSTEMCTL restart "$UNIT" && echo "changed: service $UNIT restarted"
        print_daemon_key
        ;;
    restart)
        [ -f "$UNIT_DIR/$UNIT" ] || fail "the daemon is not installed on this Pi: run make deploy first"
        RESTART=1
        restart_if_needed
        ;;
    remove)
        if [ -f "$UNIT_DIR/$UNIT" ]; then
            $SYSTEMCTL disable --now --quiet "$UNIT" || true
            rm -f "$UNIT_DIR/$UNIT"
            $SYSTEMCTL daemon-reload
            echo "removed: $UNIT_DIR/$UNIT (service stopped)"
        else
            echo "unchanged: no $UNIT installed"
        fi
        rm -rf "$PREFIX"/venv-* "$PREFIX/current"
        rmdir "$PREFIX" 2>/dev/null || true
        echo "removed: $PREFIX"
        if [ "${PURGE:-0}" = 1 ]; then
            rm -rf "$STATE" "$ETC"
            echo "removed: $STATE (journal, keys) and $ETC (config)"
        else
            echo "kept: $STATE (journal, keys) and $ETC (config); PURGE=1 removes them"
        fi
        ;;
    *) fail "unknown action $ACTION" ;;
esac
