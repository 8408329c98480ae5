// The tutorial's drawing: the participant's pad (or keyboard) as an inline SVG, each control
// with a callout saying what it does in position mode and in angular mode, and the two toggles
// (mode switch, gripper). The words come from the bridge (GET /tutorial/layout: the input
// service's mapping files, common/pad_layout.py); only where each control sits on the drawing
// is here. Used by the tutorial page, the survey page and the headset client.

const W = 1200, H = 600;
const BOX_W = 330, BOX_H = 92, GAP = 12;

// Where each control is drawn (the layout's "where"), and on which side its callout goes.
const PAD_ANCHORS = {
  l2: [450, 92, 'left'], l1: [450, 128, 'left'], left_stick: [515, 335, 'left'], dpad: [405, 235, 'left'],
  r2: [750, 92, 'right'], r1: [750, 128, 'right'], right_stick: [685, 335, 'right'],
  triangle: [800, 192, 'right'], circle: [840, 232, 'right'], cross: [800, 272, 'right'], square: [760, 232, 'right'],
};
// The keyboard: keys by row and column (a 62 px grid), and where the cursor keys sit.
const KEY = 58, PITCH = 62, KX = 370, KY = 180;
const ROWS = ['qwert', 'asdfg', 'zxcvbnm'];
function keyAt(ch) {
  for (let r = 0; r < ROWS.length; r++) {
    const c = ROWS[r].indexOf(ch);
    if (c >= 0) return [KX + r * 20 + c * PITCH + KEY / 2, KY + r * PITCH + KEY / 2];
  }
  return null;
}
const ARROWS = { up: [600, 466], down: [600, 528], left: [538, 528], right: [662, 528] };  // below the space bar
const SPACE = [KX + 60, KY + 3 * PITCH, 300];  // x, y, width of the space bar

function keyAnchor(where) {
  if (where === 'key_space') return [SPACE[0] + SPACE[2] / 2, SPACE[1] + KEY / 2, 'right'];
  const keysOf = where.slice(4).split('');
  const pts = keysOf.map(keyAt).filter(Boolean);
  if (!pts.length) return null;
  const x = pts.reduce((a, p) => a + p[0], 0) / pts.length, y = pts.reduce((a, p) => a + p[1], 0) / pts.length;
  return [x, y, x < KX + 2 * PITCH + 40 ? 'left' : 'right'];
}

const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c]));

function padBody(title) {
  // a PlayStation-style pad: body with two grips, triggers, shoulder buttons, d-pad, face buttons, sticks
  const face = ([x, y], sym) => `<circle cx="${x}" cy="${y}" r="17" class="btn"/><text x="${x}" y="${y + 6}" class="sym">${sym}</text>`;
  return `
    <rect x="405" y="70" width="90" height="40" rx="14" class="trigger"/><text x="450" y="96" class="part">L2</text>
    <rect x="705" y="70" width="90" height="40" rx="14" class="trigger"/><text x="750" y="96" class="part">R2</text>
    <rect x="410" y="116" width="80" height="22" rx="8" class="shoulder"/><text x="450" y="132" class="small">L1</text>
    <rect x="710" y="116" width="80" height="22" rx="8" class="shoulder"/><text x="750" y="132" class="small">R1</text>
    <path class="body" d="M 380 150 Q 600 120 820 150 Q 900 170 910 330 Q 925 470 850 480 Q 800 485 760 400
      Q 740 370 600 370 Q 460 370 440 400 Q 400 485 350 480 Q 275 470 290 330 Q 300 170 380 150 Z"/>
    <text x="600" y="200" class="title">${esc(title)}</text>
    <path class="btn" d="M 395 205 h 20 v 20 h 20 v 20 h -20 v 20 h -20 v -20 h -20 v -20 h 20 Z"/>
    ${face(PAD_ANCHORS.triangle, '\u25b3')}${face(PAD_ANCHORS.circle, '\u25cb')}${face(PAD_ANCHORS.cross, '\u2715')}${face(PAD_ANCHORS.square, '\u25a1')}
    <circle cx="515" cy="335" r="36" class="stick"/><circle cx="515" cy="335" r="22" class="stick-top"/>
    <circle cx="685" cy="335" r="36" class="stick"/><circle cx="685" cy="335" r="22" class="stick-top"/>`;
}

function keyboardBody(used) {
  const keys = [];
  ROWS.forEach((row, r) => row.split('').forEach((ch, c) => {
    const [x, y] = keyAt(ch);
    keys.push(`<rect x="${x - KEY / 2}" y="${y - KEY / 2}" width="${KEY}" height="${KEY}" rx="8" class="key${used.has(ch) ? ' used' : ''}"/>`
      + `<text x="${x}" y="${y + 8}" class="keycap">${ch.toUpperCase()}</text>`);
  }));
  const [sx, sy, sw] = SPACE;
  keys.push(`<rect x="${sx}" y="${sy}" width="${sw}" height="${KEY}" rx="8" class="key${used.has(' ') ? ' used' : ''}"/>`
    + `<text x="${sx + sw / 2}" y="${sy + 38}" class="keycap small">space</text>`);
  const sym = { up: '\u2191', down: '\u2193', left: '\u2190', right: '\u2192' };
  for (const [name, [x, y]] of Object.entries(ARROWS)) {
    keys.push(`<rect x="${x - KEY / 2}" y="${y - KEY / 2}" width="${KEY}" height="${KEY}" rx="8" class="key used"/>`
      + `<text x="${x}" y="${y + 8}" class="keycap">${sym[name]}</text>`);
  }
  return `<text x="600" y="120" class="title">Keyboard</text>${keys.join('')}`;
}

function calloutLines(c) {
  if (c.action) return [c.action];
  const lines = [];
  if (c.position) lines.push(`position mode: ${c.position}`);
  if (c.angular) lines.push(`angular mode: ${c.angular}`);
  return lines;
}

// The SVG markup for `layout` (GET /tutorial/layout).
export function tutorialSvg(layout) {
  const keyboard = layout.pad === 'keyboard';
  const controls = [...layout.controls, layout.mode, layout.gripper];
  const anchor = (c) => (keyboard ? keyAnchor(c.where) : PAD_ANCHORS[c.where]) || [600, 300, 'right'];
  const sides = { left: [], right: [] };
  for (const c of controls) { const a = anchor(c); sides[a[2]].push([c, a]); }
  const callouts = [];
  for (const [side, list] of Object.entries(sides)) {
    list.sort((p, q) => p[1][1] - q[1][1]);
    const total = list.length * BOX_H + (list.length - 1) * GAP;
    let y = Math.max(10, (H - total) / 2);
    for (const [c, [ax, ay]] of list) {
      const x = side === 'left' ? 10 : W - BOX_W - 10;
      const edge = side === 'left' ? x + BOX_W : x;
      const toggle = c === layout.mode ? ' mode' : (c === layout.gripper ? ' gripper' : '');
      const lines = calloutLines(c).map((t, i) => `<text x="${x + 12}" y="${y + 54 + i * 24}" class="meaning">${esc(t)}</text>`);
      callouts.push(`<g class="callout${toggle}" data-where="${esc(c.where)}" data-control="${esc(c.name)}">`
        + `<line x1="${edge}" y1="${y + BOX_H / 2}" x2="${ax}" y2="${ay}" class="leader"/><circle cx="${ax}" cy="${ay}" r="5" class="dot"/>`
        + `<rect x="${x}" y="${y}" width="${BOX_W}" height="${BOX_H}" rx="10" class="box"/>`
        + `<text x="${x + 12}" y="${y + 28}" class="name">${esc(c.name)}</text>${lines.join('')}</g>`);
      y += BOX_H + GAP;
    }
  }
  const used = new Set();
  if (keyboard) for (const c of controls) (c.where === 'key_space' ? [' '] : c.where.slice(4).split('')).forEach((k) => used.add(k));
  const body = keyboard ? keyboardBody(used) : padBody(layout.title);
  return `<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 ${W} ${H}" class="tutorial-drawing" role="img"`
    + ` aria-label="${esc(layout.title)}: what each control does"><style>${STYLE}</style>`
    + `<rect width="${W}" height="${H}" rx="14" class="bg"/>${body}${callouts.join('')}</svg>`;
}

// Inside the SVG, so it looks the same inline and as an image (the headset's panel).
const STYLE = `
  .bg { fill: #0f141a; }
  text { font-family: "DejaVu Sans", "Segoe UI", system-ui, sans-serif; fill: #f4f8fb; }
  .body { fill: #34404e; stroke: #b8c8d8; stroke-width: 3; }
  .trigger, .shoulder { fill: #46566a; stroke: #b8c8d8; stroke-width: 2; }
  .btn { fill: #56677c; stroke: #dfe9f2; stroke-width: 2; }
  .stick { fill: #28313c; stroke: #dfe9f2; stroke-width: 2; } .stick-top { fill: #5f7186; }
  .part, .sym, .keycap, .title { text-anchor: middle; font-weight: 700; }
  .part { font-size: 20px; } .small { font-size: 15px; text-anchor: middle; } .sym { font-size: 18px; }
  .title { font-size: 26px; fill: #ffe9a8; }
  .key { fill: #3a4654; stroke: #8fa2b6; stroke-width: 2; } .key.used { fill: #2b5d7a; stroke: #9fe9ff; }
  .keycap { font-size: 24px; }
  .box { fill: #1b2430; stroke: #4de6ff; stroke-width: 2; }
  .mode .box { stroke: #ffd27a; } .gripper .box { stroke: #7dff9a; }
  .leader { stroke: #9fe9ff; stroke-width: 2; } .dot { fill: #9fe9ff; }
  .name { font-size: 21px; font-weight: 700; fill: #fffbe0; }
  .meaning { font-size: 18px; fill: #d9e6f2; }`;

// A sentence or two under the drawing: the two modes and the toggles, from the layout.
export function tutorialHints(layout) {
  return [
    `The arm has two modes. In position mode the controls move the gripper (forward, back, left, right, up, down); `
      + `in angular mode the same controls turn it (roll, pitch, yaw).`,
    `${layout.mode.name}: ${layout.mode.action}. ${layout.gripper.name}: ${layout.gripper.action}.`,
  ];
}

export async function fetchLayout(pad) {
  const reply = await fetch(`/tutorial/layout?pad=${encodeURIComponent(pad || '')}`, { cache: 'no-store' });
  const body = await reply.json();
  if (!reply.ok) throw new Error(body.error || `the bridge answered ${reply.status}`);
  return body;
}

// Draw `layout` into `el` (its drawing and hints); el.dataset.pad says which.
export function drawTutorial(el, layout) {
  el.dataset.pad = layout.pad;
  el.innerHTML = tutorialSvg(layout)
    + `<div class="tutorial-hints">${tutorialHints(layout).map((t) => `<p>${esc(t)}</p>`).join('')}</div>`;
}
