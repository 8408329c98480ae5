// The participant's pad, read with the Gamepad API and sent to the bridge as {"type": "pad"}
// snapshots (services/input/browser.py turns them into UserCommands with the evdev source's
// logic). Only a pad in the "standard" mapping is read (DualShock 4, DualSense and Xbox pads in
// Chrome, Edge and Firefox on Windows, macOS and Linux); without one, the page's keyboard
// (keys.js) stands in as such a pad. A snapshot goes every `periodMs` whether or not anything
// changed (the input service takes 0.25 s without one for no input), and at once on a change.

import { keyPad } from './keys.js';

const clamp = (v, lo, hi) => (Number.isFinite(v) ? Math.min(hi, Math.max(lo, v)) : 0);

export function readPad() {
  const pads = navigator.getGamepads ? [...navigator.getGamepads()] : [];
  const pad = pads.find((p) => p && p.connected && p.mapping === 'standard');
  if (!pad) return null;
  return {
    id: pad.id,
    axes: Array.from({ length: 4 }, (_, i) => clamp(pad.axes[i], -1, 1)),
    buttons: Array.from({ length: 17 }, (_, i) => clamp(pad.buttons[i] ? pad.buttons[i].value : 0, 0, 1)),
    timestamp_ms: clamp(pad.timestamp, 0, 1e15),
  };
}

// send(msg) -> true when it went out; page: "participant" or "headset". The pad is read every
// `pollMs`; a snapshot goes out at once when it differs from the last one sent (so a change waits
// for the next read, not for the next period), and every `periodMs` regardless.
export function startPadLoop(send, page, periodMs = 16, pollMs = 4) {
  let sent = 0;
  let last = null;
  let lastKey = '';
  let lastAt = -Infinity;
  const keys = keyPad();
  const timer = setInterval(() => {
    last = readPad();
    if (!last) {
      const k = keys.read();
      last = k && { id: 'keyboard', ...k, timestamp_ms: performance.now() };
    }
    if (!last) return;
    const key = `${last.axes.join(',')}|${last.buttons.join(',')}`;
    const now = performance.now();
    if (key === lastKey && now - lastAt < periodMs - pollMs / 2) return;
    if (send({ type: 'pad', axes: last.axes, buttons: last.buttons, timestamp_ms: last.timestamp_ms, page })) {
      sent++;
      lastKey = key;
      lastAt = now;
    }
  }, pollMs);
  return { stop: () => clearInterval(timer), sent: () => sent, pad: () => last, keys: () => keys.held() };
}
