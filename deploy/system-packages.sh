#!/bin/sh
# Install the Debian packages the deploy tests need on this machine: an OpenSSH server
# (the stand-in Pi), the OpenSSH client, rsync, sudo (the deploy runs `sudo -n` on the Pi)
# and systemd's analyzer (systemd-analyze verify); and the off-screen OpenGL through which
# MuJoCo renders `g2p animate --render mujoco` (EGL with Mesa's software rasteriser: no GPU
# or display needed); and Chromium, the headless browser the view's tests drive
# (tests/view_browser.py: Playwright with the system's browser, never a download of its own).
# A no-op when everything is present; run as root otherwise (make test runs it).
set -eu
missing=""
command -v sshd >/dev/null 2>&1 || [ -x /usr/sbin/sshd ] || missing="$missing openssh-server"
command -v ssh >/dev/null 2>&1 || missing="$missing openssh-client"
command -v rsync >/dev/null 2>&1 || missing="$missing rsync"
command -v systemd-analyze >/dev/null 2>&1 || missing="$missing systemd"
command -v sudo >/dev/null 2>&1 || missing="$missing sudo"
command -v chromium >/dev/null 2>&1 || missing="$missing chromium"
for package in libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0; do
    dpkg -s "$package" >/dev/null 2>&1 || missing="$missing $package"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
    echo "system packages missing:$missing; install them as root: sudo apt-get install -y$missing" >&2
    exit 1
fi
echo "installing system packages:$missing" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null
# shellcheck disable=SC2086
apt-get install -y -qq --no-install-recommends $missing >/dev/null
