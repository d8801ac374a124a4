#!/usr/bin/env bash
# Install (or --uninstall) the companion as a systemd service, with the serial-port udev rules.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
if [ "${1:-}" = "--uninstall" ]; then
  systemctl disable --now chat-pm-companion.service 2>/dev/null || true
  rm -f /etc/systemd/system/chat-pm-companion.service /etc/udev/rules.d/99-chat-pm-servo.rules
  systemctl daemon-reload
  udevadm control --reload-rules || true
  echo "uninstalled (kept /opt/chat-pm, /etc/chat-pm and the logs in /var/lib/chat-pm)"
  exit 0
fi
id chatpm >/dev/null 2>&1 || useradd --system --home /var/lib/chat-pm --shell /usr/sbin/nologin \
  --groups dialout chatpm
install -d /opt/chat-pm /etc/chat-pm
python3 -m venv /opt/chat-pm/venv
/opt/chat-pm/venv/bin/pip install "$here"
cp "$here/README.md" /opt/chat-pm/
[ -f /etc/chat-pm/companion.yaml ] || cp "$here/configs/hil.yaml" /etc/chat-pm/companion.yaml
/opt/chat-pm/venv/bin/companion check-config /etc/chat-pm/companion.yaml
install -m 0644 "$here/systemd/chat-pm-companion.service" /etc/systemd/system/
install -m 0644 "$here/systemd/99-chat-pm-servo.rules" /etc/udev/rules.d/
udevadm control --reload-rules && udevadm trigger || true
systemctl daemon-reload
systemctl enable chat-pm-companion.service
echo "installed: edit /etc/chat-pm/companion.yaml (live:), then systemctl start chat-pm-companion"
