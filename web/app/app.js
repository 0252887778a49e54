// keepsight dashboard: fleet table, per-vehicle plots, operator actions,
// replay controls. Plain JS; uPlot (from npm) draws the time series.
'use strict';

(function () {
  const WINDOW_S = 60;          // seconds shown in the time plots
  const MAX_BUF = 4000;         // samples kept per vehicle
  const TRAIL = 40;             // image-plane trail length, samples
  const IMG_W = 1280, IMG_H = 720;
  const DEG = 180 / Math.PI;
  const MODE_COLOURS = {
    J1: '#1a7f37', J2: '#bf8700', Jg: '#0969da', lost: '#cf222e', stale: '#57606a',
    paused: '#54aeff', fallback: '#8250df', escort: '#bc4c00',
  };
  const $ = (id) => document.getElementById(id);

  const S = {
    vehicles: new Map(),   // id -> VehicleSummary
    buf: new Map(),        // id -> [Sample]
    selected: null,
    mode: 'live',
    operatorEnabled: false,
    generation: null,
    dirty: true,
    plots: {},
  };

  function colourOf(mode) {
    if (MODE_COLOURS[mode]) return MODE_COLOURS[mode];
    let h = 0;
    for (const c of String(mode)) h = (h * 31 + c.charCodeAt(0)) % 360;
    return 'hsl(' + h + ',55%,45%)';
  }

  // The state label of a vehicle: colour class and text, worst first.
  function stateOf(v) {
    const s = v.last;
    if (v.link === 'stale') return ['st-stale', 'STALE'];
    if (v.paused || (s && s.mode === 'paused')) return ['st-paused', 'PAUSED'];
    if (s && (s.mode === 'lost' || s.range_m === null || s.range_m === undefined)) return ['st-lost', 'LOST'];
    if (s && s.range_m > s.range_limit_m) return ['st-out', 'OUT OF RANGE'];
    if (s && (s.mode === 'fallback' || s.solver === 'out_of_time')) return ['st-fallback', 'FALLBACK'];
    if (!s) return ['st-stale', 'NO DATA'];
    return ['st-ok', 'OK'];
  }

  const fmt = (x, d) => (x === null || x === undefined || !isFinite(x)) ? '—' : Number(x).toFixed(d);

  function token() { return $('token').value.trim(); }

  async function api(method, path, body) {
    const headers = { 'Accept': 'application/json' };
    const t = token();
    if (t) headers['Authorization'] = 'Bearer ' + t;
    if (body !== undefined) headers['Content-Type'] = 'application/json';
    const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    if (!r.ok) throw new Error((data && data.error) || ('HTTP ' + r.status));
    return data;
  }

  // ---------- data ----------
  function pushSample(id, s) {
    let b = S.buf.get(id);
    if (!b) { b = []; S.buf.set(id, b); }
    if (b.length && s.t < b[b.length - 1].t) b.length = 0; // the vehicle clock restarted
    b.push(s);
    if (b.length > MAX_BUF) b.splice(0, b.length - MAX_BUF);
    let v = S.vehicles.get(id);
    if (!v) {
      v = { id, link: 'alive', paused: false, method: '', frames: 0, commands: 0, rejected: s.rejected || 0,
        last_rejection: null, mode_switches: 0, last: null };
      S.vehicles.set(id, v);
    }
    if (v.last && v.last.mode !== s.mode) v.mode_switches += 1;
    v.last = s;
    v.frames += 1;
    v.rejected = Math.max(v.rejected, s.rejected || 0);
  }

  function setVehicles(list) {
    S.vehicles = new Map(list.map((v) => [v.id, v]));
    if (!S.selected || !S.vehicles.has(S.selected)) {
      const wanted = decodeURIComponent(location.hash.slice(1));
      S.selected = S.vehicles.has(wanted) ? wanted : (list.length ? list[0].id : null);
      if (S.selected) loadHistory(S.selected);
    }
    S.dirty = true;
  }

  async function loadHistory(id) {
    try {
      const h = await api('GET', '/api/uav/' + encodeURIComponent(id) + '/history?seconds=' + WINDOW_S * 2);
      const live = S.buf.get(id) || [];
      const lastT = h.samples.length ? h.samples[h.samples.length - 1].t : -Infinity;
      S.buf.set(id, h.samples.concat(live.filter((s) => s.t > lastT)));
      S.dirty = true;
    } catch (e) { /* the live stream fills the buffer anyway */ }
  }

  function select(id) {
    if (S.selected === id) return;
    S.selected = id;
    history.replaceState(null, '', '#' + encodeURIComponent(id));
    $('op-result').textContent = '';
    loadHistory(id);
    S.dirty = true;
  }

  function connect() {
    const es = new EventSource('/api/live');
    es.addEventListener('open', () => { $('conn').textContent = 'live'; $('conn').className = 'conn conn-ok'; });
    es.addEventListener('error', () => { $('conn').textContent = 'reconnecting'; $('conn').className = 'conn conn-bad'; });
    es.addEventListener('snapshot', (ev) => {
      const snap = JSON.parse(ev.data);
      if (S.generation !== null && snap.generation !== S.generation) {
        S.buf.clear();              // a replay seek: start over
        S.selected && loadHistory(S.selected);
      }
      S.generation = snap.generation;
      setVehicles(snap.vehicles);
      $('conn').textContent = 'live'; $('conn').className = 'conn conn-ok';
    });
    es.addEventListener('batch', (ev) => {
      const batch = JSON.parse(ev.data);
      if (batch.dropped > 0 && S.selected) loadHistory(S.selected); // this reader fell behind
      for (const e of batch.events) {
        if (e.kind === 'sample') pushSample(e.id, e.sample);
        else if (e.kind === 'vehicle') {
          const old = S.vehicles.get(e.summary.id);
          S.vehicles.set(e.summary.id, Object.assign({}, e.summary, { last: e.summary.last || (old && old.last) }));
          if (!S.selected) select(e.summary.id);
        }
      }
      S.dirty = true;
    });
  }

  // ---------- fleet table ----------
  function renderTable() {
    const tbody = document.querySelector('#fleet tbody');
    const ids = Array.from(S.vehicles.keys()).sort((a, b) => a.localeCompare(b, undefined, { numeric: true }));
    $('fleet-empty').hidden = ids.length > 0;
    const rows = new Map(Array.from(tbody.rows).map((r) => [r.dataset.id, r]));
    ids.forEach((id, i) => {
      const v = S.vehicles.get(id);
      let tr = rows.get(id);
      if (!tr) {
        tr = document.createElement('tr');
        tr.dataset.id = id;
        for (const c of ['id', 'state', 'method', 'mode', 'r', 'rm', 'rd', 'cmd', 'solve', 'rej', 'sw', 'owner']) {
          const td = document.createElement('td'); td.className = c; tr.appendChild(td);
        }
        tr.addEventListener('click', () => select(id));
      }
      if (tbody.rows[i] !== tr) tbody.insertBefore(tr, tbody.rows[i] || null);
      const [cls, label] = stateOf(v);
      tr.className = cls + (id === S.selected ? ' selected' : '');
      const s = v.last || {};
      const cells = tr.cells;
      cells[0].textContent = id;
      cells[1].innerHTML = '';
      const chip = document.createElement('span'); chip.className = 'chip ' + cls; chip.textContent = label;
      cells[1].appendChild(chip);
      cells[1].title = 'link ' + v.link + (v.paused ? ', paused by the operator' : '');
      cells[2].textContent = v.method || '—';
      cells[3].textContent = s.mode || '—';
      cells[4].textContent = fmt(s.range_m, 1);
      cells[5].textContent = fmt(s.range_limit_m, 0);
      cells[6].textContent = fmt(s.desired_radius_m, 0);
      cells[7].textContent = v.last ? fmt(s.yaw_rate * DEG, 1) + ' / ' + fmt(s.pan_rate * DEG, 1) + ' / ' + fmt(s.tilt_rate * DEG, 1) : '—';
      cells[8].textContent = fmt(s.solve_us, 0);
      cells[9].textContent = String(v.rejected);
      cells[9].title = v.last_rejection || '';
      cells[10].textContent = String(v.mode_switches);
      cells[11].textContent = v.owner || '—';
      cells[11].title = v.owner ? 'commanded by station ' + v.owner : 'no station takes it';
    });
    for (const [id, tr] of rows) if (!S.vehicles.has(id)) tr.remove();
  }

  // ---------- plots ----------
  function makePlot(el, series, opts) {
    const width = Math.max(300, el.clientWidth || 400);
    return new uPlot(Object.assign({
      width, height: 160,
      scales: { x: { time: false } },
      axes: [{ label: 't (s)', size: 30 }, { size: 64 }],
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
      series: [{ label: 't' }].concat(series),
    }, opts || {}), [[]].concat(series.map(() => [])), el);
  }

  function outsideShade(u) {
    // Shade the time where R exceeds R_M.
    const [xs, rs, rms] = [u.data[0], u.data[1], u.data[2]];
    const ctx = u.ctx;
    ctx.save();
    ctx.fillStyle = 'rgba(207,34,46,0.15)';
    let start = null;
    for (let i = 0; i <= xs.length; i++) {
      const out = i < xs.length && rs[i] !== null && rms[i] !== null && rs[i] > rms[i];
      if (out && start === null) start = xs[i];
      if (!out && start !== null) {
        const end = i < xs.length ? xs[i] : xs[xs.length - 1];
        const x0 = u.valToPos(start, 'x', true), x1 = u.valToPos(end, 'x', true);
        ctx.fillRect(x0, u.bbox.top, Math.max(1, x1 - x0), u.bbox.height);
        start = null;
      }
    }
    ctx.restore();
  }

  function ensurePlots() {
    if (S.plots.range) return;
    S.plots.range = makePlot($('plot-range'), [
      { label: 'R', stroke: '#0969da', width: 1.5, points: { show: false } },
      { label: 'R_M', stroke: '#cf222e', dash: [6, 4], points: { show: false } },
      { label: 'R_d', stroke: '#1a7f37', dash: [2, 3], points: { show: false } },
      { label: 'tightest orbit', stroke: '#9a6700', dash: [1, 3], points: { show: false } },
      { label: 'R_M − dR', stroke: '#9a6700', width: 0.75, points: { show: false } },
    ], { hooks: { drawClear: [outsideShade] } });
    S.plots.cmd = makePlot($('plot-cmd'), [
      { label: 'yaw rate', stroke: '#0969da', points: { show: false } },
      { label: 'pan rate', stroke: '#bf8700', points: { show: false } },
      { label: 'tilt rate', stroke: '#8250df', points: { show: false } },
    ]);
    S.plots.solve = makePlot($('plot-solve'), [
      { label: 'solve µs', stroke: '#57606a', points: { show: false } },
    ]);
  }

  function windowOf(b) {
    if (!b.length) return [];
    const tEnd = b[b.length - 1].t;
    let i = b.length - 1;
    while (i > 0 && b[i - 1].t >= tEnd - WINDOW_S) i--;
    return b.slice(i);
  }

  const val = (x) => (x === null || x === undefined || !isFinite(x)) ? null : x;

  function renderPlots(w) {
    ensurePlots();
    const t = w.map((s) => s.t);
    const band = (s, i) => val(s.orbit_band_m ? s.orbit_band_m[i] : null);
    S.plots.range.setData([t, w.map((s) => val(s.range_m)), w.map((s) => val(s.range_limit_m)), w.map((s) => val(s.desired_radius_m)),
      w.map((s) => band(s, 0)), w.map((s) => band(s, 1))]);
    $('plot-range').dataset.points = String(w.filter((s) => val(s.range_m) !== null).length);
    S.plots.cmd.setData([t, w.map((s) => s.yaw_rate * DEG), w.map((s) => s.pan_rate * DEG), w.map((s) => s.tilt_rate * DEG)]);
    S.plots.solve.setData([t, w.map((s) => val(s.solve_us))]);
  }

  // Size a canvas to its displayed width (sharp text at any zoom); returns
  // the context and the drawing size in CSS pixels.
  function fit(c, aspect, fixedHeight) {
    const dpr = window.devicePixelRatio || 1;
    const W = Math.max(200, c.clientWidth || 400), H = fixedHeight || Math.round(W * aspect);
    if (c.width !== Math.round(W * dpr) || c.height !== Math.round(H * dpr)) {
      c.width = Math.round(W * dpr); c.height = Math.round(H * dpr);
    }
    const ctx = c.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    return [ctx, W, H];
  }

  function renderTimeline(all, w) {
    const c = $('timeline');
    const [ctx, CW, CH] = fit(c, 0, 66);
    ctx.clearRect(0, 0, CW, CH);
    let switches = 0;
    for (let i = 1; i < all.length; i++) if (all[i].mode !== all[i - 1].mode) switches++;
    c.dataset.switches = String(switches);
    if (!w.length) return;
    const t1 = w[w.length - 1].t, t0 = Math.min(w[0].t, t1 - 1);
    const X = (t) => ((t - t0) / (t1 - t0)) * CW;
    const seen = new Set();
    // One bar per run of equal modes (no seams between samples).
    for (let i = 0; i < w.length;) {
      let j = i;
      while (j + 1 < w.length && w[j + 1].mode === w[i].mode) j++;
      const end = j + 1 < w.length ? w[j + 1].t : t1;
      const x0 = Math.floor(X(w[i].t)), x1 = Math.ceil(X(end));
      ctx.fillStyle = colourOf(w[i].mode);
      ctx.fillRect(x0, 18, Math.max(1, x1 - x0), 26);
      seen.add(w[i].mode);
      i = j + 1;
    }
    ctx.fillStyle = '#1b1f24';
    ctx.font = '11px sans-serif';
    let lastLabel = -1e9;
    for (let i = 1; i < w.length; i++) {
      if (w[i].mode === w[i - 1].mode) continue;
      const x = X(w[i].t);
      ctx.beginPath(); ctx.moveTo(x - 5, 2); ctx.lineTo(x + 5, 2); ctx.lineTo(x, 14); ctx.closePath(); ctx.fill();
      ctx.fillRect(x - 0.5, 14, 1, 34);
      if (x - lastLabel > 40) { ctx.fillText(w[i].mode, x + 3, 60); lastLabel = x; }
    }
    const legend = $('timeline-legend');
    const key = Array.from(seen).sort().join(',') + '|' + switches;
    if (legend.dataset.key !== key) {
      legend.dataset.key = key;
      legend.innerHTML = '';
      for (const m of Array.from(seen).sort()) {
        const span = document.createElement('span');
        const sw = document.createElement('span'); sw.className = 'swatch'; sw.style.background = colourOf(m);
        span.appendChild(sw); span.appendChild(document.createTextNode(m));
        legend.appendChild(span);
      }
      const n = document.createElement('span'); n.textContent = '· ' + switches + ' switches'; legend.appendChild(n);
    }
  }

  function renderImage(w) {
    const [ctx, W, H] = fit($('image-plane'), IMG_H / IMG_W);
    const k = W / IMG_W;
    ctx.fillStyle = '#1b1f24'; ctx.fillRect(0, 0, W, H);
    ctx.strokeStyle = '#444c56'; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.moveTo(W / 2, 0); ctx.lineTo(W / 2, H);
    ctx.moveTo(0, H / 2); ctx.lineTo(W, H / 2); ctx.stroke();
    const P = (p) => [(p[0] + IMG_W / 2) * k, (p[1] + IMG_H / 2) * k];
    const trail = w.slice(-TRAIL);
    const draw = (key, colour, square) => {
      const pts = trail.filter((s) => s[key]).map((s) => P(s[key]));
      ctx.strokeStyle = colour; ctx.globalAlpha = 0.6; ctx.beginPath();
      pts.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
      ctx.stroke(); ctx.globalAlpha = 1;
      const last = trail.length ? trail[trail.length - 1][key] : null;
      if (last) {
        const [x, y] = P(last);
        ctx.fillStyle = colour;
        if (square) ctx.fillRect(x - 4, y - 4, 8, 8); else { ctx.beginPath(); ctx.arc(x, y, 5, 0, 2 * Math.PI); ctx.fill(); }
      }
      return last;
    };
    const m = draw('pixel', '#54aeff', false);
    const i = draw('ideal_pixel', '#f0883e', true);
    ctx.fillStyle = '#d0d7de'; ctx.font = '12px sans-serif';
    ctx.fillText('(u1,v1) = ' + (m ? fmt(m[0], 0) + ', ' + fmt(m[1], 0) : 'not seen'), 8, 16);
    ctx.fillText('(u2,v2) = ' + (i ? fmt(i[0], 0) + ', ' + fmt(i[1], 0) : '—'), 8, 32);
  }

  function renderMap(all) {
    const [ctx, W, H] = fit($('map'), IMG_H / IMG_W);
    const c = { width: W, height: H };
    ctx.fillStyle = '#fff'; ctx.fillRect(0, 0, W, H);
    const track = all.slice(-1500);
    const uav = track.filter((s) => s.uav_xy).map((s) => s.uav_xy);
    const tgt = track.filter((s) => s.target_xy).map((s) => s.target_xy);
    const est = track.filter((s) => s.target_xy_estimate).map((s) => s.target_xy_estimate);
    const pts = uav.concat(tgt, est);
    if (!pts.length) {
      ctx.fillStyle = '#667'; ctx.font = '12px sans-serif'; ctx.fillText('no position data', 10, 20); return;
    }
    let [x0, x1, y0, y1] = [Infinity, -Infinity, Infinity, -Infinity];
    for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
    const span = Math.max(x1 - x0, y1 - y0, 50) * 1.15;
    const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    const k = Math.min(c.width, c.height) / span;
    const P = ([x, y]) => [c.width / 2 + (x - cx) * k, c.height / 2 - (y - cy) * k];
    const line = (ps, colour, width) => {
      ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
      ps.forEach((p, i) => { const [x, y] = P(p); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
      ctx.stroke();
    };
    line(uav, '#0969da', 1.5);
    line(tgt, '#cf222e', 1.5);
    // The estimator's target (proposed+est), dashed, beside the truth.
    ctx.setLineDash([5, 4]);
    line(est, '#bf8700', 1.5);
    ctx.setLineDash([]);
    const last = track[track.length - 1];
    if (last.uav_xy) {
      const [x, y] = P(last.uav_xy), psi = last.uav_yaw || 0;
      ctx.fillStyle = '#0969da';
      ctx.beginPath();
      ctx.moveTo(x + 10 * Math.cos(psi), y - 10 * Math.sin(psi));
      ctx.lineTo(x + 6 * Math.cos(psi + 2.5), y - 6 * Math.sin(psi + 2.5));
      ctx.lineTo(x + 6 * Math.cos(psi - 2.5), y - 6 * Math.sin(psi - 2.5));
      ctx.closePath(); ctx.fill();
    }
    if (last.target_xy) {
      const [x, y] = P(last.target_xy);
      ctx.strokeStyle = '#cf222e'; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(x - 5, y - 5); ctx.lineTo(x + 5, y + 5); ctx.moveTo(x + 5, y - 5); ctx.lineTo(x - 5, y + 5); ctx.stroke();
      if (last.target_velocity && !last.target_xy_estimate) {
        const [ve, vn] = last.target_velocity;
        ctx.strokeStyle = '#bf8700';
        ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + ve * 5 * k, y - vn * 5 * k); ctx.stroke();
      }
    }
    if (last.target_xy_estimate) {
      // Estimated position (circle) and velocity over 5 s (arrow), with the
      // velocity's 1-sigma as a circle around the arrow's tip.
      const [x, y] = P(last.target_xy_estimate);
      ctx.strokeStyle = '#bf8700'; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.arc(x, y, 5, 0, 2 * Math.PI); ctx.stroke();
      if (last.target_velocity) {
        const [ve, vn] = last.target_velocity;
        const [tx, ty] = [x + ve * 5 * k, y - vn * 5 * k];
        ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(tx, ty); ctx.stroke();
        if (last.target_velocity_std) {
          ctx.lineWidth = 1;
          ctx.beginPath(); ctx.arc(tx, ty, Math.max(2, last.target_velocity_std * 5 * k), 0, 2 * Math.PI); ctx.stroke();
        }
      }
    }
    drawWind(ctx, c, last);
    ctx.fillStyle = '#667'; ctx.font = '11px sans-serif';
    const bar = Math.pow(10, Math.floor(Math.log10(span / 3)));
    ctx.fillRect(10, c.height - 12, bar * k, 3);
    ctx.fillText(bar + ' m', 12 + bar * k, c.height - 8);
  }

  // The wind estimate as an arrow in the map's top-right corner (where the
  // air mass goes, 3 px per m/s), with its speed; nothing without one.
  function drawWind(ctx, c, last) {
    if (!last || !last.wind) return;
    const [we, wn] = last.wind;
    const speed = Math.hypot(we, wn);
    const [x, y] = [c.width - 40, 40];
    ctx.strokeStyle = '#57606a'; ctx.fillStyle = '#57606a'; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(x, y, 30, 0, 2 * Math.PI); ctx.stroke();
    if (speed > 0.05) {
      const k = Math.min(3, 28 / speed);
      const [tx, ty] = [x + we * k, y - wn * k];
      const a = Math.atan2(-(wn), we);
      ctx.beginPath(); ctx.moveTo(x - we * k, y + wn * k); ctx.lineTo(tx, ty); ctx.stroke();
      ctx.beginPath(); ctx.moveTo(tx, ty);
      ctx.lineTo(tx - 8 * Math.cos(a - 0.4), ty - 8 * Math.sin(a - 0.4));
      ctx.lineTo(tx - 8 * Math.cos(a + 0.4), ty - 8 * Math.sin(a + 0.4));
      ctx.closePath(); ctx.fill();
    }
    ctx.font = '11px sans-serif';
    ctx.fillText('wind ' + fmt(speed, 1) + ' m/s', x - 38, y + 44);
  }

  // The status line's wind part: the estimate (speed and where it blows
  // from, compass degrees) and the heading-course difference.
  function windText(s) {
    let out = '';
    if (s.wind) {
      const [we, wn] = s.wind;
      const from = (Math.atan2(-we, -wn) * 180 / Math.PI + 360) % 360;
      out += ' · wind ' + fmt(Math.hypot(we, wn), 1) + ' m/s from ' + fmt(from, 0) + '°';
    }
    if (s.crab_rad !== null && s.crab_rad !== undefined) {
      out += ' · heading − course ' + fmt(s.crab_rad * 180 / Math.PI, 1) + '°';
    }
    return out + bandText(s);
  }

  // The orbits that can hold the target now: from the tightest that keeps
  // up with its estimated speed through the air to R_M − dR.
  function bandText(s) {
    if (!s.orbit_band_m) return '';
    const [lo, hi] = s.orbit_band_m;
    return lo <= hi
      ? ' · orbits ' + fmt(lo, 0) + '–' + fmt(hi, 0) + ' m hold the target'
      : ' · no orbit holds the target (it needs ' + fmt(lo, 0) + ' m, R_M − dR is ' + fmt(hi, 0) + ' m)';
  }

  // MAV_RESULT's names (MAVLink common.xml), for the autopilot's refusals.
  const MAV_RESULT = ['ACCEPTED', 'TEMPORARILY_REJECTED', 'DENIED', 'UNSUPPORTED', 'FAILED', 'IN_PROGRESS',
    'CANCELLED', 'COMMAND_LONG_ONLY', 'COMMAND_INT_ONLY', 'COMMAND_UNSUPPORTED_MAV_FRAME'];

  // The requests the vehicle's autopilot refused, as the vehicle reports
  // them: the count and the last, with what the vehicle did instead.
  function refusalText(v) {
    const n = v.autopilot_refused || 0;
    if (!n) return '';
    const r = v.autopilot_refusal;
    let out = 'Autopilot refused ' + n + (n === 1 ? ' request' : ' requests');
    if (r) {
      out += ' · last: ' + r.request + ' → ' + (MAV_RESULT[r.result] || 'MAV_RESULT ' + r.result) +
        ' (MAV_CMD ' + r.command + ', MAV_RESULT ' + r.result + ') · ' + r.answer;
    }
    return out;
  }

  function renderDetail() {
    const id = S.selected;
    const v = id ? S.vehicles.get(id) : null;
    $('detail-title').textContent = id || '—';
    $('selected-name').textContent = id || '—';
    if (!v) return;
    const [cls, label] = stateOf(v);
    $('detail-state').className = 'chip ' + cls;
    $('detail-state').textContent = label;
    const s = v.last || {};
    $('detail-status').textContent = 'link ' + v.link + ' · mode ' + (s.mode || '—') + (s.n1 !== null && s.n1 !== undefined ? ' (n1=' + s.n1 + ')' : '') +
      ' · R ' + fmt(s.range_m, 1) + ' m · R_d ' + fmt(s.desired_radius_m, 0) + ' m · R_M ' + fmt(s.range_limit_m, 0) + ' m' +
      ' · solver ' + (s.solver || '—') + ' ' + fmt(s.solve_us, 0) + ' µs · rejected ' + v.rejected +
      (s.gimbal_control ? ' · gimbal ' + s.gimbal_control : '') +
      (v.last_rejection ? ' (last: ' + v.last_rejection + ')' : '') + windText(s);
    const tv = $('target-velocity');
    if (s.target_velocity) {
      tv.hidden = false;
      const [ve, vn] = s.target_velocity;
      tv.textContent = 'Estimated target velocity: east ' + fmt(ve, 2) + ' m/s, north ' + fmt(vn, 2) + ' m/s (speed ' +
        fmt(Math.hypot(ve, vn), 2) + ' m/s' + (s.target_velocity_std !== null && s.target_velocity_std !== undefined ? ', σ ' + fmt(s.target_velocity_std, 2) + ' m/s' : '') + ')';
    } else tv.hidden = true;
    const refused = $('autopilot-refusals');
    refused.textContent = refusalText(v);
    refused.hidden = !refused.textContent;
    const all = S.buf.get(id) || [];
    const w = windowOf(all);
    renderPlots(w);
    renderTimeline(all, w);
    renderImage(w);
    renderMap(all);
  }

  function render() {
    if (!S.dirty) return;
    S.dirty = false;
    renderTable();
    renderDetail();
  }

  // ---------- operator actions ----------
  function result(text, ok) {
    const el = $('op-result');
    el.textContent = text;
    el.className = 'status ' + (ok ? 'ok' : 'err');
  }

  function wireOperator() {
    const saved = sessionStorage.getItem('keepsight_token');
    if (saved) $('token').value = saved;
    $('token').addEventListener('change', () => {
      sessionStorage.setItem('keepsight_token', token());
      // The live stream shows it too (as the cookie, which EventSource
      // sends), so streams others leave open never take the operator's place.
      document.cookie = 'keepsight_token=' + encodeURIComponent(token()) + ';path=/;SameSite=Strict';
    });
    $('operator').addEventListener('submit', async (ev) => {
      ev.preventDefault();
      if (!S.selected) return;
      const body = {};
      const rd = $('rd-input').value.trim(), rm = $('rm-input').value.trim();
      if (rd) body.desired_radius_m = Number(rd);
      if (rm) body.range_limit_m = Number(rm);
      if (!rd && !rm) { result('enter R_d and/or R_M', false); return; }
      try {
        await api('POST', '/api/uav/' + encodeURIComponent(S.selected) + '/ranges', body);
        result('applied to ' + S.selected + (rd ? ': R_d ' + rd + ' m' : '') + (rm ? ' R_M ' + rm + ' m' : ''), true);
      } catch (e) { result(e.message, false); }
    });
    for (const [btn, action] of [['pause-btn', 'pause'], ['resume-btn', 'resume']]) {
      $(btn).addEventListener('click', async () => {
        if (!S.selected) return;
        try {
          await api('POST', '/api/uav/' + encodeURIComponent(S.selected) + '/' + action);
          result(action + 'd ' + S.selected, true);
        } catch (e) { result(e.message, false); }
      });
    }
  }

  // ---------- replay ----------
  function wireReplay() {
    $('replay-controls').hidden = false;
    $('mode-badge').textContent = 'REPLAY';
    $('mode-badge').classList.add('replay');
    $('operator').hidden = true;
    let seeking = false;
    const show = (st) => {
      $('replay-seek').max = String(st.duration_s);
      if (!seeking) $('replay-seek').value = String(st.position_s);
      $('replay-pos').textContent = fmt(st.position_s, 1) + ' / ' + fmt(st.duration_s, 1) + ' s' + (st.playing ? ' ▶' : ' ❚❚');
    };
    $('replay-play').addEventListener('click', () => api('POST', '/api/replay/play').then(show).catch(() => {}));
    $('replay-pause').addEventListener('click', () => api('POST', '/api/replay/pause').then(show).catch(() => {}));
    $('replay-seek').addEventListener('input', () => { seeking = true; });
    $('replay-seek').addEventListener('change', () => {
      api('POST', '/api/replay/seek', { t: Number($('replay-seek').value) }).then(show).catch(() => {}).finally(() => { seeking = false; });
    });
    setInterval(() => api('GET', '/api/replay').then(show).catch(() => {}), 500);
  }

  async function start() {
    wireOperator();
    try {
      const f = await api('GET', '/api/fleet');
      S.mode = f.mode;
      S.operatorEnabled = f.operator_enabled;
      if (f.mode === 'replay') wireReplay();
      setVehicles(f.vehicles);
    } catch (e) {
      $('conn').textContent = 'API error: ' + e.message; $('conn').className = 'conn conn-bad';
    }
    connect();
    setInterval(render, 100);
    window.addEventListener('resize', () => {
      for (const k of Object.keys(S.plots)) {
        const el = S.plots[k].root.parentNode;
        S.plots[k].setSize({ width: Math.max(300, el.clientWidth), height: 160 });
      }
    });
  }

  start();
})();
