// The page's keyboard as a standard-mapping pad, for a participant without one: the layout of
// services/input/keyboard.py (the terminal keyboard), turned into the snapshot a pad would give,
// so input --source browser takes it unchanged and a key means what it means in the terminal:
//   w / s (arrow up / down)      left stick up / down    +x / -x   (+roll / -roll)
//   a / d (arrow left / right)   left stick left / right +y / -y   (+pitch / -pitch)
//   r / f                        right stick up / down   +z / -z   (+yaw / -yaw)
//   m                            Cross (button 0)        toggle mode
//   space                        Circle (button 1)       toggle gripper
//   shift                        SLOW_FRACTION of the speed
// A page has real key releases (no autorepeat guessing as in a terminal). A key held while the
// page loses focus or is hidden is released: its keyup would never come.

//: keyboard.py's KeyboardConfig.slow_fraction.
export const SLOW_FRACTION = 0.3;
//: dualshock4.toml's deadzone (input --source browser's default mapping): a stick value is scaled
//: from the deadzone's edge, so the slow deflection is sent as the value that lands on SLOW_FRACTION.
export const DEADZONE = 0.12;
export const SLOW_AXIS = DEADZONE + SLOW_FRACTION * (1 - DEADZONE);

//: letter -> [standard-mapping axis, value at full speed]. Up and left are -1 on a stick.
export const KEY_AXES = { w: [1, -1], s: [1, 1], a: [0, -1], d: [0, 1], r: [3, -1], f: [3, 1] };
//: letter -> standard-mapping button (the mapping's mode_button BTN_SOUTH, gripper_button BTN_EAST).
export const KEY_BUTTONS = { m: 0, ' ': 1 };
export const ARROWS = { ArrowUp: 'w', ArrowDown: 's', ArrowLeft: 'a', ArrowRight: 'd' };
//: Without a key held for this long the keyboard falls silent, so a page nobody types in does
//: not send a pad at rest over another page's real pad (input --source browser: silence = no input).
const IDLE_MS = 1000;

// The snapshot for `letters` held in press order (the last pressed of an axis' two keys wins).
export function snapshotFor(letters, slow) {
  const axes = [0, 0, 0, 0];
  const buttons = new Array(17).fill(0);
  for (const k of letters) {
    if (k in KEY_AXES) axes[KEY_AXES[k][0]] = KEY_AXES[k][1] * (slow ? SLOW_AXIS : 1);
    else if (k in KEY_BUTTONS) buttons[KEY_BUTTONS[k]] = 1;
  }
  return { axes, buttons };
}

function letterOf(e) {
  if (e.key in ARROWS) return ARROWS[e.key];
  const k = e.key.length === 1 ? e.key.toLowerCase() : '';
  if (k in KEY_AXES || k in KEY_BUTTONS) return k;
  const c = /^Key([A-Z])$/.exec(e.code); // another layout's letter on the key w sits on in QWERTY
  if (c && c[1].toLowerCase() in KEY_AXES) return c[1].toLowerCase();
  return e.code === 'Space' ? ' ' : null;
}

const typing = (t) => t && (t.isContentEditable || /^(INPUT|TEXTAREA|SELECT)$/.test(t.tagName || ''));

// Listens on `target` (window). read() -> a snapshot, or null while the keyboard is silent.
export function keyPad(target = window, now = () => performance.now()) {
  const held = new Map(); // e.code -> letter, in press order
  const tapped = new Set(); // letters pressed and released since the last read: sent once held
  let slow = false;
  let engaged = false; // a key was pressed: snapshots flow until IDLE_MS with nothing held
  let primed = false; // a pad at rest went out first, so the first press is an edge
  let lastHeld = 0;

  const releaseAll = () => { held.clear(); slow = false; };
  const down = (e) => {
    if (typing(e.target)) return;
    slow = e.shiftKey;
    const k = letterOf(e);
    if (!k) return;
    e.preventDefault(); // space must not scroll
    if (e.repeat || held.has(e.code)) return;
    if (k === 'm') { // as keyboard.py: a mode switch ends every motion (a held key now means another axis)
      for (const [code, l] of held) if (l in KEY_AXES) held.delete(code);
    }
    const axis = KEY_AXES[k] && KEY_AXES[k][0];
    for (const [code, l] of held) if (KEY_AXES[l] && KEY_AXES[l][0] === axis && l !== k) held.delete(code);
    held.set(e.code, k);
    if (!engaged) { engaged = true; primed = false; }
    lastHeld = now();
  };
  const up = (e) => {
    slow = e.shiftKey;
    const k = held.get(e.code);
    if (k === undefined) return;
    held.delete(e.code);
    tapped.add(k);
  };
  target.addEventListener('keydown', down);
  target.addEventListener('keyup', up);
  target.addEventListener('blur', releaseAll);
  document.addEventListener('visibilitychange', () => { if (document.hidden) releaseAll(); });

  return {
    read() {
      if (!engaged) return null;
      if (!primed) { primed = true; return snapshotFor([], false); }
      const letters = [...held.values()];
      for (const k of tapped) if (!letters.includes(k)) letters.unshift(k);
      tapped.clear();
      if (letters.length) lastHeld = now();
      else if (now() - lastHeld > IDLE_MS) engaged = false; // this rest snapshot is the last one
      return snapshotFor(letters, slow);
    },
    held: () => [...held.values()],
  };
}
