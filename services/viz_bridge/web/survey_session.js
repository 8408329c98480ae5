// The survey page during the session's tutorial and practice (the participant's screen): polls
// GET /session every second and shows the tutorial for the session's pad while the phase is
// "tutorial", and the practice time left while it is "practice" (body[data-phase] hides the
// "no survey" notice meanwhile: survey.css).
import { drawTutorial, fetchLayout } from './tutorial_draw.js';

const POLL_MS = 1000;
const $ = (id) => document.getElementById(id);
let drawnPad = null;

async function poll() {
  try {
    const view = await (await fetch('/session', { cache: 'no-store' })).json();
    document.body.dataset.phase = view.phase || '';
    if (view.phase === 'tutorial' && drawnPad !== view.pad) {
      drawTutorial($('survey-tutorial'), await fetchLayout(view.pad));
      drawnPad = view.pad;
    }
    $('session-tutorial').hidden = view.phase !== 'tutorial';
    $('session-practice').hidden = view.phase !== 'practice';
    const left = Math.max(0, Math.ceil(view.practice_left_s));
    $('practice-left').textContent = `${Math.floor(left / 60)}:${String(left % 60).padStart(2, '0')}`;
  } catch (err) {
    // the survey's own poll says when the bridge does not answer
  }
  setTimeout(poll, POLL_MS);
}

poll();
