// The experimenter's console. Plain JS. The page joins /experimenter/ws (its cookie carries the
// token), draws every view the bridge pushes (session, enabled controls, health table, faults)
// and sends each press as {"type": "action", "action", "reason"}; the bridge answers "sent"
// (with the action_id it published) or "refused" (why). A press the runner has taken shows as
// SessionStatus.last_action == that id. End session needs a second press within 5 s.

'use strict';

(() => {
  const $ = (id) => document.getElementById(id);
  let socket = null;
  let view = null;
  let pending = null;       // the action_id of the newest press, until the runner reports it
  let armedEnd = 0;         // performance.now() until which End session is armed
  const fmt = (v, digits) => (v === null || v === undefined || v === '' ? '\u2013'
    : (typeof v === 'number' && digits !== undefined ? v.toFixed(digits) : String(v)));

  function reply(text, bad) { $('reply').textContent = text; $('reply').className = bad ? 'warn' : ''; }

  function drawSession(s) {
    document.body.dataset.phase = s ? s.phase : '';
    const set = (id, v) => { $(id).textContent = v; };
    if (!s) {
      for (const id of ['participant', 'condition', 'phase', 'round', 'alpha', 'object', 'attempt', 'elapsed', 'trials', 'practice', 'pad']) set(id, '\u2013');
      $('runner').hidden = false;
      $('runner').textContent = 'No study runner heard yet.';
      return;
    }
    set('participant', fmt(s.participant));
    set('condition', fmt(s.condition));
    set('phase', s.waiting_for ? `${s.phase} (waiting for ${s.waiting_for.replaceAll('_', ' ')})` : s.phase);
    set('round', s.round < 0 ? '\u2013' : String(s.round));
    set('alpha', fmt(s.alpha, 2));
    set('object', fmt(s.object));
    set('attempt', s.object ? String(s.attempt) : '\u2013');
    set('elapsed', `${s.elapsed_s.toFixed(1)} s`);
    set('trials', `${s.trials_done} / ${s.trials_total}`);
    set('practice', s.phase === 'practice' ? `${Math.ceil(s.practice_left_s)} s` : '\u2013');
    set('pad', s.pad || 'keyboard');
    const stale = s.age_s !== null && s.age_s > 3;
    $('runner').hidden = !stale;
    $('runner').textContent = stale ? `The study runner has been silent for ${Math.round(s.age_s)} s.` : '';
    if (pending && s.last_action === pending) { reply(`The runner took it (${pending.slice(0, 8)}).`); pending = null; }
  }

  function drawHealth(h) {
    $('health').tHead.innerHTML = `<tr>${h.header.map((c) => `<th>${esc(c)}</th>`).join('')}</tr>`;
    $('health').tBodies[0].innerHTML = h.rows.map((r) => `<tr data-service="${esc(r[0])}" class="${r[1] === 'yes' ? '' : 'down'}">`
      + `${r.map((c) => `<td>${esc(c)}</td>`).join('')}</tr>`).join('');
  }

  function drawFaults(faults) {
    $('faults').innerHTML = faults.length ? faults.map((f) => {
      const when = f.fault_ns ? new Date(f.fault_ns / 1e6).toLocaleTimeString() : '';
      return `<li>${esc(when)} round ${f.round}, object ${esc(f.object || '\u2013')}: ${esc(f.service || 'rig')}`
        + `${f.reason ? ` \u2013 ${esc(f.reason)}` : ''}</li>`;
    }).join('') : '<li class="none">none</li>';
  }

  function drawControls() {
    const enabled = (view && view.enabled) || {};
    const reason = $('reason').value.trim();
    for (const b of document.querySelectorAll('button[data-action]')) {
      const a = b.dataset.action;
      b.disabled = !(view && view.connected && socket && socket.readyState === WebSocket.OPEN && enabled[a])
        || (b.dataset.reason && !reason);
      if (a === 'end_session') b.textContent = performance.now() < armedEnd ? 'Really end the session?' : 'End session';
    }
  }

  function draw(v) {
    view = v;
    drawSession(v.session);
    drawHealth(v.health);
    drawFaults(v.faults);
    drawControls();
  }

  function esc(s) { return String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c])); }

  function press(action) {
    if (action === 'end_session' && performance.now() >= armedEnd) {
      armedEnd = performance.now() + 5000;
      setTimeout(drawControls, 5100);
      drawControls();
      return;
    }
    armedEnd = 0;
    const needsReason = document.querySelector(`button[data-action="${action}"]`).dataset.reason;
    const reason = needsReason ? $('reason').value.trim() : '';
    socket.send(JSON.stringify({ type: 'action', action, reason }));
    reply(`${action.replaceAll('_', ' ')}: sending\u2026`);
  }

  for (const b of document.querySelectorAll('button[data-action]')) b.addEventListener('click', () => press(b.dataset.action));
  $('reason').addEventListener('input', drawControls);

  function connect() {
    socket = new WebSocket(`wss://${location.host}/experimenter/ws`);
    socket.onopen = () => { $('link').textContent = 'bridge connected'; $('link').className = ''; drawControls(); };
    socket.onclose = () => {
      $('link').textContent = 'bridge: reconnecting\u2026'; $('link').className = 'warn';
      drawControls();
      setTimeout(connect, 1000);
    };
    socket.onmessage = (event) => {
      const msg = JSON.parse(event.data);
      if (msg.type === 'console') draw(msg);
      else if (msg.type === 'sent') {
        pending = msg.action_id;
        reply(`${msg.action.replaceAll('_', ' ')}: sent (${msg.action_id.slice(0, 8)}), waiting for the runner\u2026`);
        if (msg.action === 'redo_trial' || msg.action === 'skip_object') { $('reason').value = ''; drawControls(); }
      } else if (msg.type === 'refused') reply(`Not sent: ${msg.error}`, true);
    };
  }
  connect();
  window.__console = { view: () => view, press, connected: () => socket && socket.readyState === WebSocket.OPEN };
})();
