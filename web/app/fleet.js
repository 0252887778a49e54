// keepsight dashboard, fleet view: one map of every vehicle and its target
// (R_M drawn around each target) and an alarm list sorted by severity.
// Clicking a vehicle on the map or an alarm selects it in the fleet table
// (the table row's own click handler shows its detail). Polls /api/fleet;
// owns nothing of app.js.
'use strict';

(function () {
  const POLL_MS = 500;
  const $ = (id) => document.getElementById(id);

  // Alarm kinds, most severe first; `test` reads a vehicle summary.
  const ALARMS = [
    { kind: 'failsafe', label: 'FAILSAFE', sev: 0, test: (v) => v.failsafe === true,
      text: () => 'flying its onboard failsafe loiter' },
    { kind: 'stale', label: 'STALE', sev: 0, test: (v) => v.link === 'stale',
      text: () => 'no data or liveliness lost: no commands sent' },
    { kind: 'uncommanded', label: 'UNCOMMANDED', sev: 1, test: (v) => v.uncommanded === true,
      text: (v) => v.uncommanded_reason || 'no command is reaching it' },
    { kind: 'out_of_range', label: 'OUT OF RANGE', sev: 1,
      test: (v) => v.link !== 'stale' && v.last && v.last.range_m != null && v.last.range_m > v.last.range_limit_m,
      text: (v) => 'R ' + v.last.range_m.toFixed(0) + ' m > R_M ' + v.last.range_limit_m.toFixed(0) + ' m' },
    { kind: 'too_fast', label: 'TOO FAST', sev: 2,
      test: (v) => v.link !== 'stale' && v.last && v.last.orbit_band_m && v.last.orbit_band_m[0] > v.last.orbit_band_m[1],
      text: (v) => 'no orbit holds the target: it needs ' + v.last.orbit_band_m[0].toFixed(0) + ' m, R_M − dR is ' +
        v.last.orbit_band_m[1].toFixed(0) + ' m' },
    { kind: 'lost', label: 'LOST', sev: 2,
      test: (v) => v.link !== 'stale' && !v.paused && v.last && (v.last.mode === 'lost' || v.last.range_m == null),
      text: () => 'target not seen' },
    { kind: 'fallback', label: 'FALLBACK', sev: 2,
      test: (v) => v.link !== 'stale' && v.last && (v.last.mode === 'fallback' || v.last.solver === 'out_of_time'),
      text: (v) => 'solver ' + v.last.solver },
    { kind: 'autopilot_refused', label: 'REFUSED', sev: 2, test: (v) => refusalsRose(v),
      text: (v) => v.autopilot_refused + ' refused by the autopilot; last: ' +
        (v.autopilot_refusal ? v.autopilot_refusal.request + ': ' + v.autopilot_refusal.answer : '—') },
  ];
  const SEV_CLASS = ['sev-critical', 'sev-warning', 'sev-notice'];

  // The autopilot's refusals a vehicle reports: a notice for
  // REFUSAL_NOTICE_MS after its count last rose (or changed to another
  // non-zero count: a restarted bridge), the first sight of a non-zero count
  // included, since this page had not seen those refusals yet.
  const REFUSAL_NOTICE_MS = 30000;
  const refusals = new Map();   // id -> {count, rose: ms}
  function noteRefusals(fleet) {
    const now = Date.now();
    for (const v of fleet.vehicles) {
      const n = v.autopilot_refused || 0;
      const was = refusals.get(v.id) || { count: 0, rose: -Infinity };
      refusals.set(v.id, { count: n, rose: n > 0 && n !== was.count ? now : was.rose });
    }
  }
  function refusalsRose(v) {
    const r = refusals.get(v.id);
    return !!r && r.count > 0 && Date.now() - r.rose < REFUSAL_NOTICE_MS;
  }

  // The alarms of a fleet response, most severe first, then by vehicle id.
  function alarmsOf(fleet) {
    const out = [];
    const st = fleet.station || {};
    if (st.recording_error) {
      out.push({ id: null, kind: 'recording_failed', label: 'RECORDING FAILED', sev: 0, text: String(st.recording_error) });
    }
    if (st.saturated) {
      out.push({ id: null, kind: 'saturated', label: 'SATURATED', sev: 1,
        text: 'frames wait too long: ' + st.frames_superseded + ' superseded, ' + st.frames_late + ' late of ' +
          st.frames_received + '; ' + st.shed + ' vehicles shed to other stations' });
    }
    if (st.full) {
      out.push({ id: null, kind: 'full', label: 'FULL', sev: 2,
        text: 'commands ' + st.commanding + ' of ' + st.slots + ' slots (max_vehicles ' + st.max_vehicles +
          '): new vehicles go to other stations (' + (st.stations || []).length + ' alive)' });
    }
    for (const v of fleet.vehicles) {
      for (const a of ALARMS) if (a.test(v)) out.push({ id: v.id, kind: a.kind, label: a.label, sev: a.sev, text: a.text(v) });
    }
    const byId = (a, b) => String(a.id).localeCompare(String(b.id), undefined, { numeric: true });
    return out.sort((a, b) => a.sev - b.sev || byId(a, b));
  }

  function select(id) {
    const row = document.querySelector('#fleet tbody tr[data-id="' + CSS.escape(id) + '"]');
    if (row) row.click();
  }

  function selectedId() {
    const t = $('selected-name');
    return t ? t.textContent : '';
  }

  // ---------- alarm list ----------
  // One element per alarm (its kind and vehicle), kept from one poll to
  // the next and updated in place: a click or the keyboard focus on an
  // alarm is never lost to a redraw.
  function alarmItem(a, key) {
    const li = document.createElement('li');
    li.dataset.key = key;
    li.dataset.kind = a.kind;
    if (a.id !== null) {
      li.dataset.id = a.id;
      li.tabIndex = 0;
      li.addEventListener('click', () => select(a.id));
      li.addEventListener('keydown', (ev) => { if (ev.key === 'Enter') select(a.id); });
    }
    const label = document.createElement('span');
    label.className = 'alarm-label';
    label.textContent = a.label;
    const who = document.createElement('b');
    who.textContent = a.id === null ? 'station' : a.id;
    const what = document.createElement('span');
    what.className = 'alarm-text';
    li.append(label, who, what);
    return li;
  }

  function renderAlarms(alarms) {
    const list = $('alarms');
    $('alarm-count').textContent = alarms.length ? String(alarms.length) : 'none';
    $('alarm-count').className = 'chip ' + (alarms.length ? SEV_CLASS[alarms[0].sev] : 'st-ok');
    const old = new Map();
    for (const li of list.children) old.set(li.dataset.key, li);
    let at = 0;
    for (const a of alarms) {
      const key = a.kind + '/' + (a.id === null ? '' : a.id);
      const li = old.get(key) || alarmItem(a, key);
      old.delete(key);
      li.className = 'alarm ' + SEV_CLASS[a.sev];
      li.querySelector('.alarm-text').textContent = a.text;
      if (list.children[at] !== li) list.insertBefore(li, list.children[at] || null);
      at += 1;
    }
    for (const li of old.values()) li.remove();
  }

  // ---------- fleet map ----------
  let drawn = [];   // [{id, x, y}] canvas positions of the UAVs, for clicks

  function colourOf(v, alarms) {
    const a = alarms.find((x) => x.id === v.id);
    if (!a) return '#1a7f37';
    return ['#cf222e', '#b35900', '#8250df'][a.sev];
  }

  // Above this many vehicles the map takes the panel's full width and the
  // alarm list goes below it.
  const MANY = 20;

  function renderMap(fleet, alarms) {
    const canvas = $('fleet-map');
    document.querySelector('.fleet-view').classList.toggle('many', fleet.vehicles.length > MANY);
    const dpr = window.devicePixelRatio || 1;
    const W = canvas.clientWidth || 600;
    const H = Math.round(W * 0.5);
    if (canvas.width !== Math.round(W * dpr)) { canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr); }
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = '#fff'; ctx.fillRect(0, 0, W, H);
    const placed = fleet.vehicles.filter((v) => v.last && (v.last.uav_xy || v.last.target_xy || v.last.target_xy_estimate));
    drawn = [];
    if (!placed.length) {
      ctx.fillStyle = '#667'; ctx.font = '12px sans-serif'; ctx.fillText('no position data', 10, 20);
      canvas.dataset.vehicles = '0';
      return;
    }
    const targetOf = (s) => s.target_xy || s.target_xy_estimate;
    let [x0, x1, y0, y1] = [Infinity, -Infinity, Infinity, -Infinity];
    const grow = (x, y, r) => { x0 = Math.min(x0, x - r); x1 = Math.max(x1, x + r); y0 = Math.min(y0, y - r); y1 = Math.max(y1, y + r); };
    for (const v of placed) {
      const s = v.last;
      if (s.uav_xy) grow(s.uav_xy[0], s.uav_xy[1], 0);
      const t = targetOf(s);
      if (t) grow(t[0], t[1], s.range_limit_m || 0);
    }
    const pad = 14;
    const k = Math.min((W - 2 * pad) / Math.max(x1 - x0, 50), (H - 2 * pad) / Math.max(y1 - y0, 50));
    const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    const P = ([x, y]) => [W / 2 + (x - cx) * k, H / 2 - (y - cy) * k];
    const sel = selectedId();
    // R_M circles first, then targets, then UAVs and labels on top.
    for (const v of placed) {
      const s = v.last, t = targetOf(s);
      if (!t) continue;
      const [x, y] = P(t);
      ctx.strokeStyle = colourOf(v, alarms); ctx.globalAlpha = 0.55; ctx.lineWidth = v.id === sel ? 2.5 : 1;
      ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.arc(x, y, Math.max(2, s.range_limit_m * k), 0, 2 * Math.PI); ctx.stroke();
      ctx.setLineDash([]); ctx.globalAlpha = 1;
      ctx.strokeStyle = '#cf222e'; ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.moveTo(x - 4, y - 4); ctx.lineTo(x + 4, y + 4); ctx.moveTo(x + 4, y - 4); ctx.lineTo(x - 4, y + 4); ctx.stroke();
    }
    ctx.font = (placed.length > MANY ? 10 : 11) + 'px sans-serif';
    for (const v of placed) {
      const s = v.last;
      if (!s.uav_xy) continue;
      const [x, y] = P(s.uav_xy), psi = s.uav_yaw || 0;
      const c = colourOf(v, alarms);
      if (v.id === sel) { ctx.strokeStyle = '#0969da'; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(x, y, 10, 0, 2 * Math.PI); ctx.stroke(); }
      ctx.fillStyle = c;
      ctx.beginPath();
      ctx.moveTo(x + 8 * Math.cos(psi), y - 8 * Math.sin(psi));
      ctx.lineTo(x + 5 * Math.cos(psi + 2.5), y - 5 * Math.sin(psi + 2.5));
      ctx.lineTo(x + 5 * Math.cos(psi - 2.5), y - 5 * Math.sin(psi - 2.5));
      ctx.closePath(); ctx.fill();
      ctx.fillStyle = '#1b1f24';
      ctx.fillText(v.id, x + 7, y - 6);
      drawn.push({ id: v.id, x, y });
    }
    ctx.fillStyle = '#667'; ctx.font = '11px sans-serif';
    const span = Math.max(x1 - x0, y1 - y0, 50);
    const bar = Math.pow(10, Math.floor(Math.log10(span / 3)));
    ctx.fillRect(10, H - 12, bar * k, 3);
    ctx.fillText(bar + ' m', 12 + bar * k, H - 8);
    canvas.dataset.vehicles = String(drawn.length);
    canvas.dataset.positions = JSON.stringify(drawn.map((d) => [d.id, Math.round(d.x), Math.round(d.y)]));
  }

  function onMapClick(ev) {
    const r = $('fleet-map').getBoundingClientRect();
    const x = ev.clientX - r.left, y = ev.clientY - r.top;
    let best = null, bestD = 18;
    for (const d of drawn) {
      const dist = Math.hypot(d.x - x, d.y - y);
      if (dist < bestD) { best = d; bestD = dist; }
    }
    if (best) select(best.id);
  }

  async function poll() {
    try {
      const r = await fetch('/api/fleet', { headers: { Accept: 'application/json' } });
      if (!r.ok) return;
      const fleet = await r.json();
      noteRefusals(fleet);
      const alarms = alarmsOf(fleet);
      renderAlarms(alarms);
      renderMap(fleet, alarms);
    } catch (e) {
      // The live stream's badge already shows a lost server.
    }
  }

  function start() {
    if (!$('fleet-map')) return;
    $('fleet-map').addEventListener('click', onMapClick);
    poll();
    setInterval(poll, POLL_MS);
  }

  start();
})();
