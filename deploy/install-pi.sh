#!/usr/bin/env bash
# Install wheelarm as a boot service on Raspberry Pi OS (Bookworm or later), from a checkout:
#     sudo deploy/install-pi.sh
# Run again to update: the config and the token stay. Next steps: the message at the end and
# the README's "Install on a Raspberry Pi".
set -euo pipefail

if [[ $EUID -ne 0 ]]; then
    echo "run me with sudo" >&2
    exit 1
fi
SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX=/opt/wheelarm

# picamera2 and lgpio come from the OS: pip cannot build them against libcamera.
apt-get install -y python3-venv python3-picamera2 python3-lgpio rsync

id wheelarm >/dev/null 2>&1 || useradd --system --home-dir "$PREFIX" --shell /usr/sbin/nologin wheelarm
for group in video gpio spi dialout; do
    getent group "$group" >/dev/null && usermod -aG "$group" wheelarm
done

mkdir -p "$PREFIX"
rsync -a --delete --exclude .git --exclude venv --exclude .venv "$SRC/" "$PREFIX/src/"
# --system-site-packages: the venv sees the OS's picamera2 and lgpio.
[[ -d "$PREFIX/venv" ]] || python3 -m venv --system-site-packages "$PREFIX/venv"
"$PREFIX/venv/bin/pip" install --upgrade pip
# The constraints keep the OS's numpy 1.x, which picamera2 is built against (numpy 2 breaks it).
"$PREFIX/venv/bin/pip" install -c "$PREFIX/src/deploy/constraints-pi.txt" "$PREFIX/src"
chown -R wheelarm:wheelarm "$PREFIX"

mkdir -p /etc/wheelarm
[[ -f /etc/wheelarm/config.yaml ]] || install -m 0644 "$SRC/config.pi.yaml" /etc/wheelarm/config.yaml
if [[ ! -f /etc/wheelarm/env ]]; then
    # systemd reads it as root before dropping to the wheelarm user: root-only is enough.
    (umask 077 && echo "WHEELARM_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(16))')" \
        > /etc/wheelarm/env)
fi
# The calibration commands rewrite the config and keep a backup beside it.
chown wheelarm:wheelarm /etc/wheelarm /etc/wheelarm/config.yaml

raspi-config nonint do_spi 0 || echo "enable SPI yourself: sudo raspi-config" >&2
install -m 0644 "$SRC/deploy/99-wheelarm-serial.rules" /etc/udev/rules.d/
udevadm control --reload-rules && udevadm trigger --subsystem-match=usb-serial
install -m 0644 "$SRC/deploy/wheelarm.service" /etc/systemd/system/wheelarm.service
install -d /etc/systemd/journald.conf.d
install -m 0644 "$SRC/deploy/journald-wheelarm.conf" /etc/systemd/journald.conf.d/wheelarm.conf
systemctl try-restart systemd-journald.service
systemctl daemon-reload
systemctl enable wheelarm.service
systemctl try-restart wheelarm.service  # an update: the running service gets the new code

cat <<DONE
Installed. Next:
  1. edit /etc/wheelarm/config.yaml (serial port by id: ls /dev/serial/by-id/)
  2. sudo systemctl stop wheelarm      (if it runs: it holds the camera and the serial port)
  3. sudo -u wheelarm $PREFIX/venv/bin/wheelarm doctor --config /etc/wheelarm/config.yaml
     and the calibrations (README: Install on a Raspberry Pi), the same way
  4. sudo systemctl start wheelarm     (it starts by itself at every boot)
The phone's pairing token: sudo cat /etc/wheelarm/env
DONE
