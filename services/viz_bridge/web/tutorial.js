// The tutorial page: the pad the study runner names (SessionStatus.pad, from GET /session,
// polled every second so a pad chosen later is drawn), or ?pad= when given.
import { drawTutorial, fetchLayout } from './tutorial_draw.js';

const POLL_MS = 1000;
const fixed = new URLSearchParams(location.search).get('pad');
const box = document.getElementById('tutorial');
const notice = document.getElementById('notice');
let drawn = null;

function say(text) { notice.hidden = !text; notice.textContent = text || ''; }

async function show(pad) {
  if (pad === drawn) return;
  try {
    drawTutorial(box, await fetchLayout(pad));
    drawn = pad;
    document.body.dataset.state = 'drawn';
    say('');
  } catch (err) {
    say(`No drawing for this pad: ${err.message}`);
  }
}

async function poll() {
  try {
    const view = await (await fetch('/session', { cache: 'no-store' })).json();
    await show(view.pad || '');
  } catch (err) {
    say('The bridge does not answer; retrying\u2026');
  }
  setTimeout(poll, POLL_MS);
}

if (fixed !== null) show(fixed); else poll();
