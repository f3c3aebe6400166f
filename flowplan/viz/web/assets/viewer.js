/* flowplan viewer: scenes, plans and closed-loop rollouts on a 2D canvas.
 *
 * Data comes either embedded in the page (<script id="flowplan-data">, `flowplan view --static`)
 * or from the local server (`flowplan view`): api/index.json lists the entries, api/item/N.json
 * is entry N. Item layout: flowplan/viz/web/document.py. Coordinates are metres in a local frame
 * (x right, y up); invalid states are null. No libraries: the canvas 2D API draws a WOMD scene
 * (thousands of map points, hundreds of tracks) well inside one frame.
 *
 * window.flowplanViewer exposes the state for tests and the console.
 */
(function () {
  "use strict";

  // ---- colours and styles (match flowplan/viz/scene.py) ----
  const TYPE_COLOR = { 0: "#7f7f7f", 1: "#1f77b4", 2: "#2ca02c", 3: "#9467bd", 4: "#8c564b" };
  const TYPE_NAME = { 0: "unset", 1: "vehicle", 2: "pedestrian", 3: "cyclist", 4: "other" };
  const SDC = "#d62728", PLAN_RAW = "#ff7f0e", PRED = "#8e44ad", GOAL = "#e6a700", EXPERT = "#2ca02c";
  const YELLOW = new Set([4, 5, 6, 7, 8]), BROKEN = new Set([1, 4, 5]), DOUBLE = new Set([3, 5, 7, 8]);
  const SIGNAL = { 1: "#e02020", 4: "#e02020", 7: "#e02020", 2: "#f0a000", 5: "#f0a000", 8: "#f0a000",
                   3: "#22b14c", 6: "#22b14c", 0: "#bbbbbb" };
  const SERIES = { log: ["#555555", []], plan: [SDC, []], raw: [PLAN_RAW, [5, 3]], ego: [SDC, []],
                   tick: ["#1f77b4", [4, 2]], expert: [EXPERT, [2, 2]] };
  const LAYERS = [
    ["map", "map", "#909090", true], ["signals", "signals", "#22b14c", true],
    ["history", "history", "#1f77b4", true], ["future", "log future", "#7fb3df", true],
    ["samples", "K samples", "#f2a0a0", true], ["raw", "plan before QP", PLAN_RAW, true],
    ["plan", "plan after QP", SDC, true], ["preds", "predictions", PRED, true],
    ["goal", "goal", GOAL, true], ["expert", "expert / route", EXPERT, true],
    ["labels", "ids", "#444444", false], ["follow", "follow ego", "#d62728", false],
  ];

  const $ = (id) => document.getElementById(id);
  const state = {
    ready: false, index: [], items: {}, cur: -1, item: null, step: 0, playing: false, rate: 1,
    view: { cx: 0, cy: 0, scale: 4 }, layers: {}, errors: [], draws: 0, mapCache: null, mouse: null,
  };
  window.flowplanViewer = state;
  LAYERS.forEach(([k, , , on]) => (state.layers[k] = on));

  function fail(msg) {
    state.errors.push(String(msg));
    const b = $("banner");
    b.hidden = false;
    b.textContent = state.errors.slice(-3).join("\n");
  }
  window.addEventListener("error", (e) => fail(e.message || e));
  window.addEventListener("unhandledrejection", (e) => fail(e.reason && e.reason.message || e.reason));

  // ---- data: embedded or served ----
  const embedded = (() => {
    const el = document.getElementById("flowplan-data");
    return el ? JSON.parse(el.textContent) : null;
  })();

  async function fetchJSON(url) {
    const r = await fetch(url);
    if (!r.ok) throw new Error(url + ": HTTP " + r.status + " " + (await r.text()).slice(0, 200));
    return r.json();
  }
  // a static page stores each replayed scene's map once; its rollouts refer to it
  const withMap = (it) => (it.map_ref && embedded.maps ? Object.assign({}, it, { map: embedded.maps[it.map_ref] }) : it);
  const loadIndex = () => (embedded ? Promise.resolve(embedded.index) : fetchJSON("api/index.json"));
  function loadItem(n) {
    if (state.items[n]) return Promise.resolve(state.items[n]);
    const p = embedded ? Promise.resolve(withMap(embedded.items[n])) : fetchJSON("api/item/" + n + ".json");
    return p.then((it) => (state.items[n] = it));
  }

  // ---- geometry ----
  const canvas = $("map");
  const ctx = canvas.getContext("2d");
  let W = 0, H = 0, DPR = 1;
  const sx = (x) => W / 2 + (x - state.view.cx) * state.view.scale;
  const sy = (y) => H / 2 - (y - state.view.cy) * state.view.scale;
  const toWorld = (px, py) => [state.view.cx + (px - W / 2) / state.view.scale,
                               state.view.cy - (py - H / 2) / state.view.scale];

  function resize() {
    DPR = window.devicePixelRatio || 1;
    const r = canvas.getBoundingClientRect();
    W = Math.max(1, r.width); H = Math.max(1, r.height);
    canvas.width = Math.round(W * DPR); canvas.height = Math.round(H * DPR);
    state.mapCache = null;
    document.querySelectorAll(".plot canvas").forEach((c) => {
      const b = c.getBoundingClientRect();
      c.width = Math.max(1, Math.round(b.width * DPR)); c.height = Math.max(1, Math.round(b.height * DPR));
    });
    draw();
  }

  function path(g, flat, close) {
    // flat [x0, y0, x1, y1, ...] (nulls break the line)
    let pen = false;
    for (let i = 0; i + 1 < flat.length; i += 2) {
      const x = flat[i], y = flat[i + 1];
      if (x === null || y === null) { pen = false; continue; }
      if (pen) g.lineTo(sx(x), sy(y)); else { g.moveTo(sx(x), sy(y)); pen = true; }
    }
    if (close) g.closePath();
  }

  function trail(g, xs, ys, from, to) {
    // xs/ys per step (null invalid), steps [from, to]
    let pen = false;
    for (let k = Math.max(0, from); k <= to && k < xs.length; k++) {
      if (xs[k] === null) { pen = false; continue; }
      if (pen) g.lineTo(sx(xs[k]), sy(ys[k])); else { g.moveTo(sx(xs[k]), sy(ys[k])); pen = true; }
    }
  }

  function box(g, x, y, h, len, wid, fill, stroke) {
    const c = Math.cos(h), s = Math.sin(h), l = len / 2, w = wid / 2;
    g.beginPath();
    [[l, w], [l, -w], [-l, -w], [-l, w]].forEach(([a, b], i) => {
      const px = sx(x + a * c - b * s), py = sy(y + a * s + b * c);
      if (i) g.lineTo(px, py); else g.moveTo(px, py);
    });
    g.closePath();
    g.fillStyle = fill; g.fill();
    g.strokeStyle = stroke || "rgba(0,0,0,.7)"; g.lineWidth = 0.8; g.stroke();
    // heading tick: a line from the centre to the front
    g.beginPath(); g.moveTo(sx(x), sy(y)); g.lineTo(sx(x + l * c), sy(y + l * s));
    g.strokeStyle = "rgba(255,255,255,.9)"; g.lineWidth = 1; g.stroke();
  }

  function hatch(g) {
    const p = document.createElement("canvas");
    p.width = p.height = 8;
    const q = p.getContext("2d");
    q.fillStyle = "#ececec"; q.fillRect(0, 0, 8, 8);
    q.strokeStyle = "#b8b8b8"; q.lineWidth = 1.2;
    q.beginPath(); q.moveTo(0, 8); q.lineTo(8, 0); q.stroke();
    return g.createPattern(p, "repeat");
  }

  // ---- the static layer (map), redrawn only when the view or the item changes ----
  function staticLayer() {
    const key = [state.cur, state.view.cx, state.view.cy, state.view.scale, W, H, state.layers.map, state.layers.expert].join();
    if (state.mapCache && state.mapCache.key === key) return state.mapCache.canvas;
    const off = document.createElement("canvas");
    off.width = canvas.width; off.height = canvas.height;
    const g = off.getContext("2d");
    g.setTransform(DPR, 0, 0, DPR, 0, 0);
    const it = state.item;
    if (it && it.kind === "scene" && state.layers.map) drawSceneMap(g, it.map);
    if (it && it.kind === "rollout") drawRolloutMap(g, it);
    state.mapCache = { key, canvas: off };
    return off;
  }

  function drawSceneMap(g, m) {
    const fillPolys = (polys, fill, stroke) => {
      polys.forEach((p) => {
        g.beginPath(); path(g, p, true);
        g.fillStyle = fill; g.fill(); g.strokeStyle = stroke; g.lineWidth = 0.6; g.stroke();
      });
    };
    fillPolys(m.driveways, "#f3f3f3", "#d0d0d0");
    fillPolys(m.crosswalks, hatch(g), "#b0b0b0");
    fillPolys(m.speed_bumps, "#f5deb3", "#d2b48c");
    g.lineWidth = 0.8;
    m.lanes.forEach((p, i) => {
      g.beginPath(); path(g, p, false);
      g.strokeStyle = m.lane_types[i] === 3 ? "#b7dfb0" : "#c8c8c8"; g.setLineDash([]); g.stroke();
    });
    m.road_lines.forEach((p, i) => {
      const t = m.road_line_types[i];
      g.beginPath(); path(g, p, false);
      g.strokeStyle = YELLOW.has(t) ? "#e0b000" : "#9a9a9a";
      g.lineWidth = DOUBLE.has(t) ? 2.2 : 1.1;
      g.setLineDash(BROKEN.has(t) ? [6, 6] : []); g.stroke();
    });
    g.setLineDash([]);
    g.strokeStyle = "#303030"; g.lineWidth = 1.5;
    m.road_edges.forEach((p) => { g.beginPath(); path(g, p, false); g.stroke(); });
    m.stop_signs.forEach(([x, y]) => {
      g.beginPath();
      for (let k = 0; k < 8; k++) {
        const a = Math.PI / 8 + (k * Math.PI) / 4, r = 5;
        const px = sx(x) + r * Math.cos(a), py = sy(y) + r * Math.sin(a);
        if (k) g.lineTo(px, py); else g.moveTo(px, py);
      }
      g.closePath(); g.fillStyle = "#d0021b"; g.fill(); g.strokeStyle = "#fff"; g.lineWidth = 1; g.stroke();
    });
  }

  function drawRolloutMap(g, it) {
    if (state.layers.map && it.map) {
      drawSceneMap(g, it.map);  // a log replay given with its scene: the real map
    } else if (state.layers.map) {
      const p = it.lanes.points, t = it.lanes.tangents;
      // the lanes as a road surface (3.5 m wide), then their centre lines: where off-road shows
      g.strokeStyle = "#ededed"; g.lineWidth = 3.5 * state.view.scale; g.lineCap = "round"; g.beginPath();
      for (let i = 0; i + 1 < p.length; i += 2) {
        const x = p[i], y = p[i + 1], dx = t[i] * 0.6, dy = t[i + 1] * 0.6;
        g.moveTo(sx(x - dx), sy(y - dy)); g.lineTo(sx(x + dx), sy(y + dy));
      }
      g.stroke(); g.lineCap = "butt";
      g.strokeStyle = "#c4c4c4"; g.lineWidth = 1.2; g.beginPath();
      for (let i = 0; i + 1 < p.length; i += 2) {
        const x = p[i], y = p[i + 1], dx = t[i] * 0.8, dy = t[i + 1] * 0.8;
        g.moveTo(sx(x - dx), sy(y - dy)); g.lineTo(sx(x + dx), sy(y + dy));
      }
      g.stroke();
    }
    if (state.layers.expert) {
      g.beginPath(); path(g, it.route, false);
      g.strokeStyle = "#9ecae1"; g.lineWidth = 1.5; g.setLineDash([6, 4]); g.stroke();
      const e = it.expert, flat = [];
      e.x.forEach((x, k) => flat.push(x, e.y[k]));
      g.beginPath(); path(g, flat, false);
      g.strokeStyle = EXPERT; g.lineWidth = 1.3; g.setLineDash([2, 3]); g.stroke();
      g.setLineDash([]);
    }
  }

  // ---- the dynamic layers ----
  function drawSignals(g, states) {
    // [x, y, state] of each controlled lane's stop point at this step
    (states || []).forEach(([x, y, s]) => {
      g.beginPath(); g.arc(sx(x), sy(y), 4, 0, 2 * Math.PI);
      g.fillStyle = SIGNAL[s] || "#bbb"; g.fill(); g.strokeStyle = "#000"; g.lineWidth = 0.6; g.stroke();
    });
  }

  function drawAgents(g, agents, t, opts) {
    const L = state.layers;
    agents.forEach((a) => {
      const color = a.sdc ? SDC : TYPE_COLOR[a.type] || "#7f7f7f";
      if (L.history) {
        g.beginPath(); trail(g, a.x, a.y, 0, t);
        g.strokeStyle = color; g.globalAlpha = 0.75; g.lineWidth = a.sdc ? 2 : 1.1; g.setLineDash([]); g.stroke();
      }
      if (L.future && opts.future) {
        g.beginPath(); trail(g, a.x, a.y, t, a.x.length - 1);
        g.strokeStyle = color; g.globalAlpha = 0.55; g.lineWidth = a.sdc ? 1.6 : 0.9; g.setLineDash([4, 3]); g.stroke();
        g.setLineDash([]);
      }
      g.globalAlpha = 1;
      if (a.x[t] === null || a.x[t] === undefined) return;
      box(g, a.x[t], a.y[t], a.h[t], a.length, a.width, color, a.predict || a.interest ? "#000" : null);
      if (L.labels) {
        g.fillStyle = "#222"; g.font = "10px ui-monospace, monospace";
        g.fillText(String(a.id), sx(a.x[t]) + 5, sy(a.y[t]) - 5);
      }
    });
  }

  function line(g, flat, color, width, dash, alpha) {
    g.beginPath(); path(g, flat, false);
    g.strokeStyle = color; g.lineWidth = width; g.setLineDash(dash || []); g.globalAlpha = alpha === undefined ? 1 : alpha;
    g.stroke(); g.setLineDash([]); g.globalAlpha = 1;
  }

  function dot(g, flat, k, color, r) {
    if (!flat || 2 * k + 1 >= flat.length || flat[2 * k] === null) return;
    g.beginPath(); g.arc(sx(flat[2 * k]), sy(flat[2 * k + 1]), r, 0, 2 * Math.PI);
    g.fillStyle = color; g.fill(); g.strokeStyle = "#fff"; g.lineWidth = 1; g.stroke();
  }

  function drawPlan(g, p, k) {
    // p: the scene's plan; k: index into the plan's steps at the slider time (-1: before or at now)
    const L = state.layers, sel = p.selected;
    if (L.preds) p.preds.forEach((slots, s) => slots.forEach((q) => q && line(g, q, PRED, s === sel ? 1.8 : 0.9, null, s === sel ? 0.9 : 0.35)));
    if (L.samples) p.samples.forEach((q, s) => s !== sel && line(g, q, SDC, 1, null, 0.35));
    if (L.samples && L.raw) p.samples_raw.forEach((q, s) => s !== sel && line(g, q, PLAN_RAW, 0.8, [3, 3], 0.35));
    if (L.raw) line(g, p.samples_raw[sel], PLAN_RAW, 1.8, [6, 4]);
    if (L.plan) line(g, p.samples[sel], SDC, 2.6);
    if (k >= 0) {
      if (L.plan) dot(g, p.samples[sel], k, SDC, 4);
      if (L.preds) p.preds[sel].forEach((q) => q && dot(g, q, k, PRED, 3));
    }
    if (L.goal && p.goal) {
      const [x, y, h] = p.goal;
      star(g, sx(x), sy(y), 8, GOAL);
      if (h !== null) {
        g.beginPath(); g.moveTo(sx(x), sy(y)); g.lineTo(sx(x + 4 * Math.cos(h)), sy(y + 4 * Math.sin(h)));
        g.strokeStyle = GOAL; g.lineWidth = 2; g.stroke();
      }
    }
  }

  function star(g, x, y, r, color) {
    g.beginPath();
    for (let k = 0; k < 10; k++) {
      const a = -Math.PI / 2 + (k * Math.PI) / 5, rr = k % 2 ? r * 0.45 : r;
      if (k) g.lineTo(x + rr * Math.cos(a), y + rr * Math.sin(a)); else g.moveTo(x + rr * Math.cos(a), y + rr * Math.sin(a));
    }
    g.closePath(); g.fillStyle = color; g.fill(); g.strokeStyle = "#000"; g.lineWidth = 0.8; g.stroke();
  }

  function tickPlan(it, t) {
    // the plan tracked at step t: made at tick t, or the last tick that planned before it
    const plans = it.ticks.plan;
    for (let k = Math.min(t, plans.length - 1); k >= 0; k--) if (plans[k]) return k;
    return -1;
  }

  function follow(it, t) {
    if (!state.layers.follow) return;
    const ego = it.kind === "rollout" ? it.ego : it.agents.find((a) => a.sdc);
    if (ego && ego.x[t] !== null && ego.x[t] !== undefined) { state.view.cx = ego.x[t]; state.view.cy = ego.y[t]; }
  }

  function draw() {
    if (!W) return;
    const it = state.item, t = state.step;
    if (it) follow(it, t);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!it) return;
    ctx.drawImage(staticLayer(), 0, 0);
    ctx.setTransform(DPR, 0, 0, DPR, 0, 0);
    const L = state.layers;
    let hud = "";
    if (it.kind === "scene") {
      if (L.signals) drawSignals(ctx, it.signals[t]);
      drawAgents(ctx, it.agents, t, { future: true });
      if (it.plan) drawPlan(ctx, it.plan, t - it.now - 1);
      const sdc = it.agents.find((a) => a.sdc);
      hud = it.id + (t === it.now ? "  [now]" : t < it.now ? "  [history]" : "  [future]");
      if (sdc && sdc.x[t] !== null && t > 0 && sdc.x[t - 1] !== null) {
        hud += "\nego " + (Math.hypot(sdc.x[t] - sdc.x[t - 1], sdc.y[t] - sdc.y[t - 1]) / it.dt).toFixed(1) + " m/s (log)";
      }
      if (it.plan) hud += "\nNFE " + it.plan.nfe.join(" ") + "  QP " + (it.plan.qp_status[it.plan.selected] || "");
    } else {
      const e = it.ego, L2 = state.layers;
      if (L2.signals && it.signals) drawSignals(ctx, it.signals[t]);
      drawAgents(ctx, it.agents, t, { future: false });
      if (L2.history) { ctx.beginPath(); trail(ctx, e.x, e.y, 0, t); ctx.strokeStyle = SDC; ctx.globalAlpha = 0.6; ctx.lineWidth = 1.5; ctx.stroke(); ctx.globalAlpha = 1; }
      const k = tickPlan(it, t);
      if (k >= 0) {
        if (L2.preds) it.ticks.preds[k].forEach((q) => q && line(ctx, q, PRED, 1.2, null, 0.8));
        if (L2.plan) line(ctx, it.ticks.plan[k], SDC, 2.2);
      }
      if (e.x[t] !== null) box(ctx, e.x[t], e.y[t], e.h[t], e.length, e.width, SDC, "#000");
      const tk = Math.min(t, it.ticks.nfe.length - 1);
      hud = it.id + "\nv " + (e.speed[t] || 0).toFixed(1) + " m/s";
      if (tk >= 0) {
        const lat = it.ticks.latency_ms[tk];
        hud += "  NFE " + it.ticks.nfe[tk] + (lat !== null ? "  " + lat.toFixed(1) + " ms" : "") + (k !== tk ? "  (plan of tick " + k + ")" : "");
      }
    }
    const probe = hover(it, t);
    $("hud").textContent = hud + (probe ? "\n" + probe : "");
    scaleBar();
    state.draws++;
    drawPlots();
  }

  function hover(it, t) {
    // the object under the mouse at this step (within 2.5 m of its centre) and the cursor's world position
    if (!state.mouse) return "";
    const [wx, wy] = toWorld(state.mouse[0], state.mouse[1]);
    const objs = it.kind === "rollout" ? [Object.assign({ id: "ego", type: 1, sdc: true }, it.ego)].concat(it.agents)
                                       : it.agents;
    let best = null, bd = 2.5;
    objs.forEach((a) => {
      if (a.x[t] === null || a.x[t] === undefined) return;
      const d = Math.hypot(a.x[t] - wx, a.y[t] - wy);
      if (d < bd) { bd = d; best = a; }
    });
    const o = it.origin;
    let out = "x " + (wx + o[0]).toFixed(1) + "  y " + (wy + o[1]).toFixed(1) + " (world)";
    if (best) {
      const k = t > 0 && best.x[t - 1] !== null ? t - 1 : t;
      const v = k < t ? Math.hypot(best.x[t] - best.x[k], best.y[t] - best.y[k]) / it.dt : 0;
      out += "\n" + (best.sdc ? "ego " : "") + "id " + best.id + ", " + (TYPE_NAME[best.type] || "?") + ", " +
        v.toFixed(1) + " m/s, " + best.length + " x " + best.width + " m";
    }
    return out;
  }

  function scaleBar() {
    const m = [1, 2, 5, 10, 20, 50, 100, 200].find((v) => v * state.view.scale > 60) || 200;
    const x = W - 20 - m * state.view.scale, y = H - 16;
    ctx.strokeStyle = "#333"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(W - 20, y); ctx.stroke();
    ctx.fillStyle = "#333"; ctx.font = "11px system-ui"; ctx.fillText(m + " m", x, y - 4);
  }

  // ---- plots ----
  function plotSpecs(it) {
    const specs = it.plot_names.map(([name, unit]) => {
      const series = [];
      if (it.kind === "scene") {
        if (it.plots.log) series.push(["log", it.plots.log.t0, it.plots.log[name]]);
        if (it.plan && it.plan.plots.raw) series.push(["raw", it.plan.plots.raw.t0, it.plan.plots.raw[name]]);
        if (it.plan && it.plan.plots.plan) series.push(["plan", it.plan.plots.plan.t0, it.plan.plots.plan[name]]);
      } else {
        if (it.plots.ego) series.push(["ego", 0, it.plots.ego[name]]);
        if (name === "speed") {
          const k = tickPlan(it, state.step);
          if (k >= 0) series.push(["tick", k * it.dt, planSpeed(it, k)]);
        }
      }
      return { title: name.replace("_", " ") + " [" + unit + "]", series, bounds: it.bounds[name] };
    });
    if (it.kind === "scene" && it.plan && it.plan.step_sizes.length) {
      // the adaptive sampler: step size against flow time, one line per sample
      specs.push({ title: "sampler step size vs flow time (NFE " + it.plan.nfe.join(", ") + ")", flow: it.plan, bounds: null });
    } else if (it.kind === "rollout") {
      specs.push({ title: "per tick: latency [ms] (red), NFE (blue, right)", ticks: it.ticks, bounds: null });
    }
    return specs;
  }

  function planSpeed(it, k) {
    const p = it.ticks.plan[k], e = it.ego, out = [];
    let px = e.x[k], py = e.y[k];
    for (let i = 0; i + 1 < p.length; i += 2) {
      out.push(Math.hypot(p[i] - px, p[i + 1] - py) / it.dt);
      px = p[i]; py = p[i + 1];
    }
    return [out[0]].concat(out);
  }

  function ensurePlots(n) {
    const host = $("plots");
    if (host.children.length === n) return;
    host.innerHTML = "";
    for (let i = 0; i < n; i++) {
      const d = document.createElement("div"); d.className = "plot";
      const c = document.createElement("canvas"); d.appendChild(c); host.appendChild(d);
    }
    resizePlots();
  }

  function resizePlots() {
    document.querySelectorAll(".plot canvas").forEach((c) => {
      const b = c.getBoundingClientRect();
      c.width = Math.max(1, Math.round(b.width * DPR)); c.height = Math.max(1, Math.round(b.height * DPR));
    });
  }

  function axes(g, w, h, title, x0, x1, y0, y1) {
    const pad = { l: 34, r: 8, t: 14, b: 16 };
    const X = (x) => pad.l + ((x - x0) / (x1 - x0 || 1)) * (w - pad.l - pad.r);
    const Y = (y) => h - pad.b - ((y - y0) / (y1 - y0 || 1)) * (h - pad.t - pad.b);
    g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
    g.strokeStyle = "#ddd"; g.lineWidth = 1; g.strokeRect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
    g.fillStyle = "#333"; g.font = "11px system-ui"; g.fillText(title, pad.l, 11);
    g.fillStyle = "#777"; g.font = "10px system-ui";
    g.fillText(fmt(y1), 2, pad.t + 8); g.fillText(fmt(y0), 2, h - pad.b);
    g.fillText(x0.toFixed(1) + " s", pad.l, h - 3); const r = x1.toFixed(1) + " s"; g.fillText(r, w - pad.r - g.measureText(r).width, h - 3);
    return { X, Y, pad };
  }
  const fmt = (v) => (Number.isInteger(v) ? String(v) : Math.abs(v) >= 100 ? v.toFixed(0) : Math.abs(v) >= 10 ? v.toFixed(1) : v.toFixed(2));

  function range(vals, bounds) {
    let lo = Infinity, hi = -Infinity;
    vals.forEach((v) => { if (v !== null && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } });
    if (bounds) bounds.forEach((b) => { if (b !== null) { lo = Math.min(lo, b); hi = Math.max(hi, b); } });
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < 1e-6) { hi += 0.5; lo -= 0.5; }
    const m = 0.06 * (hi - lo);
    return [lo - m, hi + m];
  }

  function drawPlots() {
    const it = state.item;
    if (!it) return;
    const specs = plotSpecs(it);
    ensurePlots(specs.length);
    const canvases = document.querySelectorAll(".plot canvas");
    const tEnd = (it.num_steps - 1) * it.dt, tNow = state.step * it.dt;
    specs.forEach((spec, i) => {
      const c = canvases[i], g = c.getContext("2d");
      g.setTransform(DPR, 0, 0, DPR, 0, 0);
      const w = c.width / DPR, h = c.height / DPR;
      if (spec.flow) return flowPlot(g, w, h, spec);
      if (spec.ticks) return tickPlot(g, w, h, spec, it, tNow);
      const all = [].concat(...spec.series.map((s) => s[2] || []));
      const [y0, y1] = range(all, spec.bounds);
      const A = axes(g, w, h, spec.title, 0, tEnd, y0, y1);
      if (spec.bounds) spec.bounds.forEach((b) => {
        if (b === null) return;
        g.beginPath(); g.moveTo(A.X(0), A.Y(b)); g.lineTo(A.X(tEnd), A.Y(b));
        g.strokeStyle = "#e36"; g.setLineDash([3, 3]); g.lineWidth = 1; g.stroke(); g.setLineDash([]);
      });
      if (y0 < 0 && y1 > 0) { g.beginPath(); g.moveTo(A.X(0), A.Y(0)); g.lineTo(A.X(tEnd), A.Y(0)); g.strokeStyle = "#eee"; g.stroke(); }
      g.save();
      g.beginPath(); g.rect(A.pad.l, A.pad.t, w - A.pad.l - A.pad.r, h - A.pad.t - A.pad.b); g.clip();
      spec.series.forEach(([name, t0, vals]) => {
        if (!vals) return;
        const [color, dash] = SERIES[name];
        g.beginPath(); let pen = false;
        vals.forEach((v, k) => {
          if (v === null) { pen = false; return; }
          const x = A.X(t0 + k * it.dt), y = A.Y(v);
          if (pen) g.lineTo(x, y); else { g.moveTo(x, y); pen = true; }
        });
        g.strokeStyle = color; g.setLineDash(dash); g.lineWidth = name === "log" ? 1.2 : 1.6; g.stroke(); g.setLineDash([]);
      });
      g.restore();
      cursor(g, A, tNow, h);
      legend(g, w, spec.series.map((s) => s[0]));
    });
  }

  function cursor(g, A, t, h) {
    g.beginPath(); g.moveTo(A.X(t), A.pad.t); g.lineTo(A.X(t), h - A.pad.b);
    g.strokeStyle = "rgba(0,0,0,.45)"; g.lineWidth = 1; g.stroke();
  }

  function legend(g, w, names) {
    let x = w - 8;
    g.font = "10px system-ui";
    names.slice().reverse().forEach((n) => {
      const label = n === "raw" ? "before QP" : n === "plan" ? "after QP" : n === "tick" ? "plan at tick" : n;
      const tw = g.measureText(label).width;
      x -= tw;
      g.fillStyle = SERIES[n][0]; g.fillText(label, x, 11);
      x -= 10;
    });
  }

  function flowPlot(g, w, h, spec) {
    const p = spec.flow;
    const all = [].concat(...p.step_sizes);
    const [y0, y1] = range(all.concat([0]), null);
    const A = axes(g, w, h, spec.title, 0, 1, Math.max(0, y0), y1);
    g.fillStyle = "#777"; g.font = "10px system-ui";
    p.step_sizes.forEach((steps, s) => {
      let t = 0;
      g.beginPath(); g.moveTo(A.X(0), A.Y(steps[0] || 0));
      steps.forEach((d) => { g.lineTo(A.X(t), A.Y(d)); t += d; g.lineTo(A.X(t), A.Y(d)); });
      g.strokeStyle = s === p.selected ? SDC : "rgba(214,39,40,.35)"; g.lineWidth = s === p.selected ? 1.8 : 1; g.stroke();
    });
    // x axis is flow time here, not seconds
    g.fillStyle = "#fff"; g.fillRect(0, h - 14, w, 14);
    g.fillStyle = "#777"; g.fillText("flow time 0", A.pad.l, h - 3); g.fillText("1", w - 14, h - 3);
  }

  function tickPlot(g, w, h, spec, it, tNow) {
    const lat = spec.ticks.latency_ms, nfe = spec.ticks.nfe;
    const tEnd = (it.num_steps - 1) * it.dt;
    const [y0, y1] = range(lat, null);
    const A = axes(g, w, h, spec.title, 0, tEnd, Math.min(0, y0), y1);
    g.beginPath(); let pen = false;
    lat.forEach((v, k) => { if (v === null) { pen = false; return; } const x = A.X(k * it.dt), y = A.Y(v); if (pen) g.lineTo(x, y); else { g.moveTo(x, y); pen = true; } });
    g.strokeStyle = SDC; g.lineWidth = 1.4; g.stroke();
    const nmax = Math.max(1, ...nfe);
    g.beginPath();
    nfe.forEach((v, k) => { const x = A.X(k * it.dt), y = h - A.pad.b - (v / nmax) * (h - A.pad.t - A.pad.b); if (k) g.lineTo(x, y); else g.moveTo(x, y); });
    g.strokeStyle = "#1f77b4"; g.lineWidth = 1; g.stroke();
    g.fillStyle = "#1f77b4"; g.fillText(String(nmax), w - 22, A.pad.t + 8);
    cursor(g, A, tNow, h);
  }

  // ---- the side panel ----
  function metricText(m) {
    if (!m) return "";
    const keys = ["score", "ade", "min_ade", "fde", "nfe", "max_jerk", "comfort_ok", "status", "tracks"];
    return keys.filter((k) => m[k] !== undefined && m[k] !== null).slice(0, 3)
      .map((k) => k + " " + (typeof m[k] === "number" ? fmt(m[k]) : m[k])).join(" · ");
  }

  function fillList() {
    const body = $("scenes").tBodies[0];
    body.innerHTML = "";
    state.index.forEach((e, n) => {
      const tr = document.createElement("tr");
      tr.dataset.n = n; tr.className = "kind-" + e.kind;
      const td = (cls, html) => { const d = document.createElement("td"); if (cls) d.className = cls; d.innerHTML = html; tr.appendChild(d); };
      td("id", '<div class="sid">' + esc(e.id) + "</div>" + e.tags.map((t) => '<span class="tag">' + esc(t) + "</span>").join(""));
      td("", esc(e.split));
      td("m", esc(metricText(e.metrics)).split(" · ").join("<br>"));
      tr.addEventListener("click", () => select(n));
      body.appendChild(tr);
    });
    $("count").textContent = "(" + state.index.length + ")";
  }
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

  function filterList() {
    const q = $("filter").value.trim().toLowerCase();
    [...$("scenes").tBodies[0].rows].forEach((tr) => { tr.hidden = q !== "" && !tr.textContent.toLowerCase().includes(q); });
  }

  function fillLayers() {
    const host = $("layer-boxes");
    LAYERS.forEach(([k, label, color]) => {
      const l = document.createElement("label");
      l.innerHTML = '<input type="checkbox" data-layer="' + k + '"' + (state.layers[k] ? " checked" : "") + '><span class="swatch" style="background:' + color + '"></span>' + label;
      l.querySelector("input").addEventListener("change", (ev) => { state.layers[k] = ev.target.checked; state.mapCache = null; draw(); });
      host.appendChild(l);
    });
  }

  function setLayer(k, on) {
    state.layers[k] = on;
    const box = document.querySelector('input[data-layer="' + k + '"]');
    if (box) box.checked = on;
    state.mapCache = null;
  }

  function fillInfo(it) {
    const rows = [["id", it.id], ["source", it.source], ["kind", it.kind], ["split", it.split]];
    Object.entries(it.metrics || {}).forEach(([k, v]) => rows.push([k, typeof v === "number" ? fmt(v) : String(v)]));
    if (it.plan) {
      rows.push(["samples K", it.plan.samples.length], ["selected", it.plan.selected],
                ["QP", it.plan.qp_status.join(", ")],
                ["timings", Object.entries(it.plan.timings_ms).map(([k, v]) => k + " " + fmt(v)).join(", ") + " ms"]);
    }
    if (it.meta) Object.entries(it.meta).forEach(([k, v]) => v !== null && v !== undefined && rows.push([k, String(v)]));
    $("info-body").innerHTML = "<table>" + rows.map(([k, v]) => "<tr><td>" + esc(k) + "</td><td>" + esc(v) + "</td></tr>").join("") + "</table>";
  }

  // ---- selection, time, view ----
  function fitView(it) {
    let xs = [], ys = [];
    if (it.kind === "scene") {
      const sdc = it.agents.find((a) => a.sdc);
      if (sdc) sdc.x.forEach((x, k) => { if (x !== null) { xs.push(x); ys.push(sdc.y[k]); } });
      if (it.plan) it.plan.samples.forEach((q) => q.forEach((v, i) => (i % 2 ? ys : xs).push(v)));
      if (!xs.length) { xs = [-50, 50]; ys = [-50, 50]; }
    } else {
      it.ego.x.forEach((x, k) => { if (x !== null) { xs.push(x); ys.push(it.ego.y[k]); } });
    }
    const minx = Math.min(...xs) - 25, maxx = Math.max(...xs) + 25, miny = Math.min(...ys) - 25, maxy = Math.max(...ys) + 25;
    state.view.cx = (minx + maxx) / 2; state.view.cy = (miny + maxy) / 2;
    state.view.scale = Math.max(0.3, Math.min(W / (maxx - minx), H / (maxy - miny), 30));
  }

  function select(n) {
    return loadItem(n).then((it) => {
      state.cur = n; state.item = it; state.mapCache = null;
      [...$("scenes").tBodies[0].rows].forEach((tr) => {
        tr.classList.toggle("current", +tr.dataset.n === n);
        if (+tr.dataset.n === n && tr.scrollIntoView) tr.scrollIntoView({ block: "nearest" });
      });
      const slider = $("slider");
      slider.max = String(it.num_steps - 1);
      setLayer("follow", it.kind === "rollout");
      fitView(it);
      fillInfo(it);
      setStep(it.now);
      if (location.protocol !== "file:") history.replaceState(null, "", "#" + n);
      canvas.focus();
    }).catch((e) => fail("item " + n + ": " + e.message));
  }

  function setStep(t) {
    const it = state.item;
    if (!it) return;
    state.step = Math.max(0, Math.min(it.num_steps - 1, Math.floor(t)));
    $("slider").value = String(state.step);
    const rel = (state.step - it.now) * it.dt;
    $("time").textContent = "t = " + (state.step * it.dt).toFixed(1) + " s (" + (rel >= 0 ? "+" : "") + rel.toFixed(1) + ")";
    draw();
  }

  let timer = null, last = 0, acc = 0;
  function play(on) {
    state.playing = on;
    $("play").textContent = on ? "❚❚" : "▶";
    if (timer) cancelAnimationFrame(timer);
    timer = null;
    if (!on || !state.item) return;
    if (state.step >= state.item.num_steps - 1) setStep(0);
    last = performance.now(); acc = 0;
    const tick = (now) => {
      acc += ((now - last) / 1000) * state.rate; last = now;
      const dt = state.item.dt;
      if (acc >= dt) {
        const n = Math.floor(acc / dt); acc -= n * dt;
        if (state.step + n >= state.item.num_steps - 1) { setStep(state.item.num_steps - 1); return play(false); }
        setStep(state.step + n);
      }
      timer = requestAnimationFrame(tick);
    };
    timer = requestAnimationFrame(tick);
  }

  function bind() {
    $("slider").addEventListener("input", (e) => { play(false); setStep(+e.target.value); });
    $("play").addEventListener("click", () => play(!state.playing));
    $("prev").addEventListener("click", () => { play(false); setStep(state.step - 1); });
    $("next").addEventListener("click", () => { play(false); setStep(state.step + 1); });
    $("rate").addEventListener("change", (e) => (state.rate = +e.target.value));
    $("filter").addEventListener("input", filterList);
    window.addEventListener("keydown", (e) => {
      if (e.target.tagName === "INPUT" && e.target.type !== "range" && e.target.type !== "checkbox") return;
      const big = e.shiftKey ? 10 : 1;
      const k = e.key;
      if (k === " ") { play(!state.playing); } else if (k === "ArrowRight") { play(false); setStep(state.step + big); }
      else if (k === "ArrowLeft") { play(false); setStep(state.step - big); } else if (k === "Home") setStep(0);
      else if (k === "End") setStep(Infinity); else if (k === "]") nextScene(1); else if (k === "[") nextScene(-1);
      else if (k === "f") { setLayer("follow", !state.layers.follow); draw(); } else if (k === "r" && state.item) { fitView(state.item); state.mapCache = null; draw(); }
      else if (k === "+" || k === "=") zoom(1.25, W / 2, H / 2); else if (k === "-") zoom(0.8, W / 2, H / 2);
      else return;
      e.preventDefault();
    });
    let drag = null;
    canvas.addEventListener("mousedown", (e) => { drag = { x: e.clientX, y: e.clientY, cx: state.view.cx, cy: state.view.cy }; canvas.classList.add("dragging"); });
    window.addEventListener("mouseup", () => { drag = null; canvas.classList.remove("dragging"); });
    canvas.addEventListener("mousemove", (e) => {
      const r = canvas.getBoundingClientRect();
      state.mouse = [e.clientX - r.left, e.clientY - r.top];
      if (!drag) draw();
    });
    canvas.addEventListener("mouseleave", () => { state.mouse = null; draw(); });
    window.addEventListener("mousemove", (e) => {
      if (!drag) return;
      if (state.layers.follow) setLayer("follow", false);
      state.view.cx = drag.cx - (e.clientX - drag.x) / state.view.scale;
      state.view.cy = drag.cy + (e.clientY - drag.y) / state.view.scale;
      draw();
    });
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      const r = canvas.getBoundingClientRect();
      zoom(Math.exp(-e.deltaY * 0.0015), e.clientX - r.left, e.clientY - r.top);
    }, { passive: false });
    window.addEventListener("resize", resize);
  }

  function zoom(f, px, py) {
    const v = state.view;
    const [wx, wy] = toWorld(px, py);  // this point stays under the cursor
    v.scale = Math.max(0.05, Math.min(200, v.scale * f));
    v.cx = wx - (px - W / 2) / v.scale; v.cy = wy + (py - H / 2) / v.scale;
    draw();
  }

  function nextScene(d) {
    const rows = [...$("scenes").tBodies[0].rows].filter((r) => !r.hidden).map((r) => +r.dataset.n);
    if (!rows.length) return;
    const i = rows.indexOf(state.cur);
    select(rows[(i + d + rows.length) % rows.length]);
  }

  // ---- start ----
  fillLayers();
  bind();
  resize();
  loadIndex().then((index) => {
    state.index = index;
    fillList();
    const fromHash = parseInt(location.hash.slice(1), 10);
    return index.length ? select(fromHash >= 0 && fromHash < index.length ? fromHash : 0) : null;
  }).then(() => { state.ready = true; document.body.dataset.ready = "1"; })
    .catch((e) => { fail(e.message || e); state.ready = true; document.body.dataset.ready = "1"; });
})();
