// The study's post-round survey page (the experimenter's screen). Plain JS, no framework.
//
// Every POLL_MS the page asks the bridge for the survey being asked (GET /survey/current:
// state none | pending | answered, the request, whether the study runner still asks for it).
// A new request id draws a new form; the same request keeps the form and what was chosen in it.
// Submit sends {"request_id", "answers": {item: 1..5}} (POST /survey/answer) only once every
// statement has an answer; the bridge checks it again and answers 400/409 with a message
// naming the items at fault, shown here. After an accepted submit the page thanks and waits
// for the next survey. A survey re-asked for the same participant and round (the runner
// resumed after a crash) keeps the choices made in the form it replaces.

'use strict';

(() => {
  const POLL_MS = 1000;
  const $ = (id) => document.getElementById(id);
  let shown = null;       // the request drawn in the form
  let sending = false;

  function show(state) {
    document.body.dataset.state = state;
    for (const [id, on] of [['loading', state === 'loading'], ['waiting', state === 'none'],
      ['survey', state === 'pending'], ['thanks', state === 'answered']]) {
      $(id).hidden = !on;
    }
  }

  function notice(text) {
    $('notice').hidden = !text;
    $('notice').textContent = text || '';
  }

  function message(text) {
    $('message').hidden = !text;
    $('message').textContent = text || '';
  }

  function who(req) {
    $('who').textContent = `Participant ${req.participant} \u00b7 round ${req.round} \u00b7 alpha ${req.alpha.toFixed(2)}`;
  }

  function chosen() {
    const out = {};
    for (const input of $('items').querySelectorAll('input[type=radio]:checked')) {
      out[input.name] = Number(input.value);
    }
    return out;
  }

  function sameSurvey(a, b) {
    return a && b && a.participant === b.participant && a.round === b.round
      && a.items.map((i) => i.id).join() === b.items.map((i) => i.id).join();
  }

  function count() {
    const answered = Object.keys(chosen()).length;
    $('count').textContent = `${answered} of ${shown.items.length} answered`;
  }

  function mark(items) {
    for (const li of $('items').children) {
      li.classList.toggle('missing', items.includes(li.dataset.item));
    }
  }

  function draw(req) {
    const keep = sameSurvey(shown, req) ? chosen() : {};
    shown = req;
    document.body.dataset.request = req.request_id;
    const list = $('items');
    list.replaceChildren();
    req.items.forEach((item) => {
      const li = document.createElement('li');
      li.className = 'item';
      li.dataset.item = item.id;
      const set = document.createElement('fieldset');
      const legend = document.createElement('legend');
      legend.textContent = item.text;
      const scale = document.createElement('div');
      scale.className = 'scale';
      req.scale.forEach((label, i) => {
        const value = i + 1;
        const option = document.createElement('label');
        const input = document.createElement('input');
        input.type = 'radio';
        input.name = item.id;
        input.value = String(value);
        input.checked = keep[item.id] === value;
        const number = document.createElement('span');
        number.className = 'number';
        number.textContent = String(value);
        const text = document.createElement('span');
        text.className = 'label';
        text.textContent = label;
        option.append(input, number, text);
        scale.append(option);
      });
      set.append(legend, scale);
      li.append(set);
      list.append(li);
    });
    message('');
    $('submit').disabled = false;
    count();
    window.scrollTo(0, 0);
  }

  $('survey').addEventListener('change', (e) => {
    const li = e.target.closest('li.item');
    if (li) li.classList.remove('missing');
    if (!$('items').querySelector('li.missing')) message('');
    count();
  });

  $('survey').addEventListener('submit', async (e) => {
    e.preventDefault();
    if (!shown || sending) return;
    const answers = chosen();
    const missing = shown.items.filter((i) => !(i.id in answers));
    if (missing.length) {
      mark(missing.map((i) => i.id));
      const numbers = missing.map((i) => shown.items.indexOf(i) + 1);
      message(`Please answer every statement: ${numbers.join(', ')} ${missing.length === 1 ? 'still needs' : 'still need'} an answer.`);
      $('items').querySelector('li.missing input')?.focus();
      return;
    }
    sending = true;
    $('submit').disabled = true;
    const request = shown.request_id;
    try {
      const reply = await fetch('/survey/answer', {
        method: 'POST', headers: { 'Content-Type': 'application/json' },
        body: JSON.stringify({ request_id: request, answers }),
      });
      const body = await reply.json().catch(() => ({ ok: false, error: `the bridge answered ${reply.status}`, items: [] }));
      if (reply.ok && body.ok) {
        message('');
        show('answered');
      } else {
        mark(body.items || []);
        message(`Not accepted: ${body.error}`);
      }
    } catch (err) {
      message(`The answers were not sent (the bridge does not answer: ${err}). Submit again.`);
    } finally {
      sending = false;
      $('submit').disabled = false;
    }
  });

  async function poll() {
    try {
      const reply = await fetch('/survey/current', { cache: 'no-store' });
      const view = await reply.json();
      const req = view.request;
      if (!view.connected) {
        notice('This bridge is not connected to a rig: no survey can reach it.');
      } else if (view.stale) {
        notice(`The study runner has not asked for this survey for ${Math.round(view.asked_s_ago)} s (has it stopped?). `
          + 'Answers cannot be recorded until it asks again; keep this page open.');
      } else {
        notice('');
      }
      if (view.state === 'pending') {
        if (!shown || shown.request_id !== req.request_id) draw(req);
        who(req);
        if (document.body.dataset.state !== 'pending') show('pending');
      } else if (view.state === 'answered') {
        who(req);
        document.body.dataset.request = req.request_id;
        show('answered');
      } else {
        $('who').textContent = '';
        show('none');
      }
    } catch (err) {
      notice('The bridge does not answer; retrying\u2026');
    }
    setTimeout(poll, POLL_MS);
  }

  poll();
})();
