// khsim view: the tabletop page. Plain JavaScript, no build step, no network beyond its
// own server. Live: binary frames over the WebSocket (layout in khsim/sinks/view/frames.py);
// playback: one binary timeline from /api/timeline (khsim/sinks/view/playback.py); edit: a draft
// checked by the server's scenario validator (/api/check) and saved (/api/save).
// The look follows khsim/sinks/render/topdown.py and palette.py.
"use strict";
(() => {
  // "1 lamp", "2 lamps": a count with its noun.
  const plural = (count, noun, many) => `${count} ${count === 1 ? noun : many || noun + "s"}`;
  // ------------------------------------------------------------------ constants
  // The robot's body (radius, height, IR sensor layout) comes with the server's hello
  // (khsim/base/body.py is its one definition); nothing is drawn before it.
  let BODY_R = 0, BODY_H = 0, IR_POLAR = [], IR_DIR = [];
  function setBody(b) {
    BODY_R = b.radius_mm; BODY_H = b.height_mm; // an object held higher than BODY_H is drawn over the robots
    IR_POLAR = b.ir_polar_deg.map((d) => (d * Math.PI) / 180);
    IR_DIR = b.ir_direction_deg.map((d) => (d * Math.PI) / 180);
  }
  const IR_NAMES = ["0 L90", "1 L45", "2 L10", "3 R10", "4 R45", "5 R90", "6 BR", "7 BL"]; // sensor: where it looks
  const RAY_MIN = 6, RAY_MAX = 60, RAY_LEVELS = 6; // mm; a ray's length follows its reading
  const GOAL_R = 22, LAMP_R = 14;
  const TRAIL_STEP = 2.0, TRAIL_MAX = 4000; // mm between trail points; points per robot
  const SPEEDS = [0.1, 0.25, 0.5, 1, 2, 4, 8, 16, 32, 64, 128, null]; // null: as fast as it goes
  const DRIVE = 12; // speed units (8 mm/s each) for the arrow keys
  const C = {
    backdrop: "rgb(28,32,38)", table: [238, 234, 226], grid: "rgb(220,216,208)",
    wall: "rgb(56,62,70)", obstacle: "rgb(78,84,92)", edge: "rgb(42,46,52)",
    shadow: "rgb(192,188,180)", text: "rgb(245,245,245)", lamp: "rgb(245,197,66)",
  };
  // The robots' colours: khsim/base/palette.py's rule, its numbers from the server's hello.
  let PALETTE = null; // nothing is drawn before the hello
  function setPalette(p) { if (p && Array.isArray(p.base_rgb) && p.base_rgb.length) PALETTE = p; }

  function hsv(h, s, v) {
    const i = Math.floor(h * 6), f = h * 6 - i, p = v * (1 - s), q = v * (1 - s * f);
    const t = v * (1 - s * (1 - f));
    return [[v, t, p], [q, v, p], [p, v, t], [p, q, v], [t, p, v], [v, p, q]][i % 6];
  }
  function robotRGB(i) {
    const P = PALETTE;
    if (!P) return [128, 128, 128];
    const c = i < P.base_rgb.length ? P.base_rgb[i] : hsv((i * P.golden) % 1.0, P.saturation, P.value);
    return c.map((x) => Math.round(x * 255));
  }
  const blend = (a, b, w) => a.map((x, k) => Math.round(x * (1 - w) + b[k] * w));
  const css = (c) => `rgb(${c[0]},${c[1]},${c[2]})`;
  const RAY_COLORS = [...Array(RAY_LEVELS).keys()].map((k) =>
    css(blend([165, 160, 150], [235, 40, 40], k / (RAY_LEVELS - 1))));
  let colors = [], trailColors = [], rimColors = [];
  function makeColors(n) {
    colors = []; trailColors = []; rimColors = [];
    for (let i = 0; i < n; i++) {
      const c = robotRGB(i);
      colors.push(css(c)); trailColors.push(css(blend(c, C.table, 0.45)));
      rimColors.push(css(blend(c, [0, 0, 0], 0.45)));
    }
  }

  // The session's token, from the URL `khsim view` printed (`/?token=...`): the socket,
  // the timeline and edit mode's requests carry it; the server refuses them without it.
  const TOKEN = new URLSearchParams(location.search).get("token") || "";
  const TOKEN_HEADERS = { "X-Khsim-Token": TOKEN };

  // ------------------------------------------------------------------ state
  const V = {
    mode: "live", editing: false, scene: null, n: 0, title: "",
    poses: new Float32Array(0), prox: new Uint16Array(0), amb: new Uint16Array(0),
    enc: new Int32Array(0), speeds: new Float32Array(0), held: new Uint8Array(0),
    t: 0, seq: -1, stamp: 0, paused: false, speed: null, stepUnit: "tick",
    caps: {}, note: "", ended: null, connected: false,
    goals: [], waypoints: [], paths: [], trails: [], events: [], rows: [], serial: [],
    controllers: [], controller: null,
    selected: null, dirty: true, drawnSeq: -1, rtf: [],
  };
  const stats = { frames: 0, states: 0, drawMs: [], latencyMs: [], since: performance.now() };
  const $ = (id) => document.getElementById(id);
  const canvas = $("table");
  const ctx = canvas.getContext("2d");
  const base = document.createElement("canvas"); // background + trails
  const bctx = base.getContext("2d");
  const G = { scale: 1, ox: 0, oy: 0, w: 0, h: 0, dpr: 1 };
  let ws = null, nextId = 1;

  // ------------------------------------------------------------------ geometry
  function world() { return V.editing ? E.scene : V.scene; }
  function layout() {
    const w = canvas.clientWidth, h = canvas.clientHeight, dpr = window.devicePixelRatio || 1;
    G.w = w; G.h = h; G.dpr = dpr;
    canvas.width = Math.max(1, Math.round(w * dpr)); canvas.height = Math.max(1, Math.round(h * dpr));
    base.width = canvas.width; base.height = canvas.height;
    const s = world();
    if (!s) return;
    const m = Math.max(8, 0.03 * Math.min(w, h)), bottom = m + 22;
    const leg = !V.editing && w >= 560 ? LEGEND_W : 0; // the legend's strip, right of the table
    G.scale = Math.max(1e-6, Math.min((w - 2 * m - leg) / s.width, (h - m - bottom) / s.height));
    G.ox = (w - leg - s.width * G.scale) / 2;
    G.legend = leg ? { x: w - leg - m / 2, y: m, w: leg } : null;
    G.oy = m + (h - m - bottom - s.height * G.scale) / 2 + s.height * G.scale;
    redrawBase();
    placeIdle();
    V.dirty = true;
  }
  const toPx = (x, y) => [G.ox + x * G.scale, G.oy - y * G.scale];
  const toMm = (px, py) => [(px - G.ox) / G.scale, (G.oy - py) / G.scale];

  // ------------------------------------------------------------------ the static layer
  function redrawBase() {
    const s = world();
    bctx.setTransform(G.dpr, 0, 0, G.dpr, 0, 0);
    bctx.fillStyle = C.backdrop;
    bctx.fillRect(0, 0, G.w, G.h);
    if (!s) return;
    const [x0, y0] = toPx(0, s.height), tw = s.width * G.scale, th = s.height * G.scale;
    bctx.fillStyle = css(C.table);
    bctx.fillRect(x0, y0, tw, th);
    const step = Math.max(s.width, s.height) <= 4000 ? 100 : 500;
    if (step * G.scale >= 6) {
      bctx.strokeStyle = C.grid; bctx.lineWidth = 1; bctx.beginPath();
      for (let x = step; x < s.width; x += step) { const p = toPx(x, 0)[0]; bctx.moveTo(p, y0); bctx.lineTo(p, y0 + th); }
      for (let y = step; y < s.height; y += step) { const p = toPx(0, y)[1]; bctx.moveTo(x0, p); bctx.lineTo(x0 + tw, p); }
      bctx.stroke();
    }
    for (const o of s.obstacles) { polygonPath(bctx, o.polygon, 6, -6); bctx.fillStyle = C.shadow; bctx.fill(); }
    for (const o of s.obstacles) {
      polygonPath(bctx, o.polygon, 0, 0);
      bctx.fillStyle = C.obstacle; bctx.fill();
      bctx.strokeStyle = C.edge; bctx.lineWidth = 2; bctx.stroke();
    }
    bctx.strokeStyle = C.wall; bctx.lineWidth = Math.max(1, 12 * G.scale);
    bctx.strokeRect(x0, y0, tw, th);
    for (const light of s.lights || []) drawLamp(bctx, light.position);
    drawScaleBar(bctx, s);
    if (!V.editing) { drawLegend(bctx, s); for (let i = 0; i < V.trails.length; i++) drawTrail(i, 0); }
  }
  // The legend: each robot's colour and id, then what the marks on the table mean.
  const LEGEND_W = 168, LEGEND_ROBOTS = 12;
  function drawLegend(c, s) {
    const L = G.legend;
    if (!L) { G.legendItems = []; return; }
    const items = [], row = 17;
    let y = L.y + 8;
    const n = Math.min(V.n, LEGEND_ROBOTS);
    for (let i = 0; i < n; i++) items.push({ kind: "robot", i, text: `robot ${i}` });
    if (V.n > n) items.push({ kind: "more", text: `... ${V.n - n} more robots` });
    items.push({ kind: "goal", text: "goal" }, { kind: "trail", text: "trail" },
      { kind: "waypoint", text: "next waypoint" }, { kind: "ray", text: "IR ray (red: near)" });
    if ((s.lights || []).length) items.push({ kind: "lamp", text: "lamp" });
    if (s.obstacles.length) items.push({ kind: "obstacle", text: "obstacle" });
    const h = items.length * row + 14;
    G.legendH = h;
    c.fillStyle = "rgba(20,22,26,0.85)"; c.fillRect(L.x, L.y, L.w, h);
    c.strokeStyle = "#555"; c.lineWidth = 1; c.strokeRect(L.x + 0.5, L.y + 0.5, L.w - 1, h - 1);
    c.font = "12px system-ui, sans-serif"; c.textBaseline = "middle"; c.textAlign = "start";
    G.legendItems = [];
    for (const it of items) {
      const cy = y + row / 2, sx = L.x + 16, tx = L.x + 32;
      if (it.kind === "robot") {
        c.beginPath(); c.arc(sx, cy, 6, 0, 2 * Math.PI); c.fillStyle = colors[it.i]; c.fill();
        c.strokeStyle = rimColors[it.i]; c.stroke();
      } else if (it.kind === "goal") {
        c.strokeStyle = "#ddd"; c.lineWidth = 1.5; c.beginPath(); c.arc(sx, cy, 6, 0, 2 * Math.PI);
        c.moveTo(sx - 5, cy); c.lineTo(sx + 5, cy); c.moveTo(sx, cy - 5); c.lineTo(sx, cy + 5); c.stroke();
      } else if (it.kind === "trail") {
        c.strokeStyle = css(blend(robotRGB(0), C.table, 0.45)); c.lineWidth = 2.5; c.beginPath(); c.moveTo(sx - 8, cy + 3); c.lineTo(sx + 8, cy - 3); c.stroke();
      } else if (it.kind === "waypoint") {
        c.strokeStyle = "#ddd"; c.lineWidth = 1.5; c.setLineDash([3, 2]); c.beginPath(); c.moveTo(sx - 9, cy); c.lineTo(sx + 2, cy); c.stroke(); c.setLineDash([]);
        c.beginPath(); c.arc(sx + 5, cy, 3.5, 0, 2 * Math.PI); c.stroke();
      } else if (it.kind === "ray") {
        c.lineWidth = 2; c.strokeStyle = RAY_COLORS[0]; c.beginPath(); c.moveTo(sx - 9, cy + 4); c.lineTo(sx - 5, cy + 4); c.stroke();
        c.strokeStyle = RAY_COLORS[RAY_LEVELS - 1]; c.beginPath(); c.moveTo(sx - 3, cy - 3); c.lineTo(sx + 9, cy - 3); c.stroke();
      } else if (it.kind === "lamp") {
        c.beginPath(); c.arc(sx, cy, 5, 0, 2 * Math.PI); c.fillStyle = C.lamp; c.fill();
      } else if (it.kind === "obstacle") {
        c.fillStyle = C.obstacle; c.fillRect(sx - 7, cy - 5, 14, 10); c.strokeStyle = C.edge; c.strokeRect(sx - 7, cy - 5, 14, 10);
      }
      c.fillStyle = C.text; c.fillText(it.text, tx, cy);
      G.legendItems.push({ ...it, x: sx, y: cy });
      y += row;
    }
  }
  function polygonPath(c, poly, dx, dy) {
    c.beginPath();
    poly.forEach(([x, y], k) => { const [px, py] = toPx(x + dx, y + dy); k ? c.lineTo(px, py) : c.moveTo(px, py); });
    c.closePath();
  }
  function drawLamp(c, [x, y]) {
    const [px, py] = toPx(x, y), r = Math.max(3, LAMP_R * G.scale);
    c.strokeStyle = C.lamp; c.lineWidth = Math.max(1, r * 0.18); c.beginPath();
    for (let k = 0; k < 8; k++) {
      const a = (k * Math.PI) / 4;
      c.moveTo(px + Math.cos(a) * r * 1.3, py + Math.sin(a) * r * 1.3);
      c.lineTo(px + Math.cos(a) * r * 1.9, py + Math.sin(a) * r * 1.9);
    }
    c.stroke();
    c.beginPath(); c.arc(px, py, r, 0, 2 * Math.PI); c.fillStyle = C.lamp; c.fill();
    c.strokeStyle = "rgb(150,110,20)"; c.lineWidth = 1.5; c.stroke();
  }
  function drawScaleBar(c, s) {
    const target = 0.15 * G.w;
    const cands = [10, 20, 50, 100, 200, 250, 500, 1000, 2000, 5000, 10000];
    let len = 10;
    for (const v of cands) if (v * G.scale <= target) len = v;
    const x0 = G.ox, y = Math.min(G.h - 6, G.oy + 16), x1 = x0 + len * G.scale;
    c.strokeStyle = C.text; c.lineWidth = 2; c.beginPath();
    c.moveTo(x0, y); c.lineTo(x1, y); c.moveTo(x0, y - 5); c.lineTo(x0, y + 5); c.moveTo(x1, y - 5); c.lineTo(x1, y + 5);
    c.stroke();
    c.fillStyle = C.text; c.font = "12px system-ui, sans-serif"; c.textBaseline = "middle";
    const label = len < 1000 ? `${len / 10} cm` : `${len / 1000} m`;
    c.fillText(label, x1 + 8, y);
    G.scaleBar = { left: x0, right: x1 + 8 + c.measureText(label).width, top: y - 6, bottom: y + 6 };
  }
  function drawTrail(i, from) {
    const tr = V.trails[i];
    if (!tr || tr.length - from < 2) return;
    bctx.strokeStyle = trailColors[i]; bctx.lineWidth = 2.5; bctx.lineJoin = "round"; bctx.beginPath();
    let [px, py] = toPx(tr[from][0], tr[from][1]);
    bctx.moveTo(px, py);
    for (let k = from + 1; k < tr.length; k++) { [px, py] = toPx(tr[k][0], tr[k][1]); bctx.lineTo(px, py); }
    bctx.stroke();
  }
  function addTrailPoints() {
    for (let i = 0; i < V.n; i++) {
      const tr = V.trails[i], x = V.poses[3 * i], y = V.poses[3 * i + 1];
      const last = tr[tr.length - 1];
      if (last && (x - last[0]) ** 2 + (y - last[1]) ** 2 < TRAIL_STEP * TRAIL_STEP) continue;
      tr.push([x, y]);
      if (tr.length > TRAIL_MAX) { V.trails[i] = tr.filter((_, k) => k % 2 === 0 || k === tr.length - 1); layout(); continue; }
      if (!V.editing) drawTrail(i, Math.max(0, tr.length - 2));
    }
  }

  // ------------------------------------------------------------------ what moves
  function draw() {
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(base, 0, 0);
    ctx.setTransform(G.dpr, 0, 0, G.dpr, 0, 0);
    if (V.editing) { drawDraft(); return; }
    if (!V.scene) return;
    drawGoals(); drawWaypoints(); drawRays(); drawObjects(false); drawRobots(); drawObjects(true);
    if (drag && drag.moved) drawGhost(drag.robot, drag.x, drag.y);
  }
  function drawGoals() {
    const r = GOAL_R * G.scale, arm = 12 * G.scale;
    ctx.lineWidth = Math.max(1.5, 3 * Math.min(1, G.scale * 4));
    V.goals.forEach((g, i) => {
      if (!g) return;
      const [px, py] = toPx(g[0], g[1]);
      ctx.strokeStyle = colors[i]; ctx.beginPath(); ctx.arc(px, py, r, 0, 2 * Math.PI);
      ctx.moveTo(px - arm, py); ctx.lineTo(px + arm, py); ctx.moveTo(px, py - arm); ctx.lineTo(px, py + arm);
      ctx.stroke();
    });
  }
  function drawWaypoints() {
    const r = Math.max(1.5, 5 * G.scale);
    for (let i = 0; i < V.n; i++) {
      const path = V.paths[i];
      if (path && path.length) {
        ctx.strokeStyle = colors[i]; ctx.lineWidth = 1; ctx.beginPath();
        path.forEach(([x, y], k) => { const [px, py] = toPx(x, y); k ? ctx.lineTo(px, py) : ctx.moveTo(px, py); });
        ctx.stroke();
        ctx.fillStyle = rimColors[i];
        for (const [x, y] of path) { const [px, py] = toPx(x, y); ctx.fillRect(px - r / 2, py - r / 2, r, r); }
      }
      const wp = V.waypoints[i];
      if (wp) { // the planner's next target: a line from the robot and a ring
        const [px, py] = toPx(wp[0], wp[1]), [rx, ry] = toPx(V.poses[3 * i], V.poses[3 * i + 1]);
        ctx.setLineDash([4, 3]); ctx.strokeStyle = colors[i]; ctx.lineWidth = 1.5; ctx.beginPath();
        ctx.moveTo(rx, ry); ctx.lineTo(px, py); ctx.stroke(); ctx.setLineDash([]);
        ctx.beginPath(); ctx.arc(px, py, Math.max(3, 8 * G.scale), 0, 2 * Math.PI); ctx.stroke();
      }
    }
  }
  function drawRays() {
    const paths = RAY_COLORS.map(() => new Path2D());
    const P = V.poses, R = V.prox;
    for (let i = 0; i < V.n; i++) {
      const x = P[3 * i], y = P[3 * i + 1], h = P[3 * i + 2];
      for (let k = 0; k < 8; k++) {
        const v = R[8 * i + k], a = h + IR_POLAR[k], d = h + IR_DIR[k];
        const len = RAY_MIN + (RAY_MAX - RAY_MIN) * Math.min(1, v / 1023);
        const ox = x + BODY_R * Math.cos(a), oy = y + BODY_R * Math.sin(a);
        const [p0x, p0y] = toPx(ox, oy), [p1x, p1y] = toPx(ox + len * Math.cos(d), oy + len * Math.sin(d));
        const lvl = Math.min(RAY_LEVELS - 1, Math.floor((v / 1023) * RAY_LEVELS));
        paths[lvl].moveTo(p0x, p0y); paths[lvl].lineTo(p1x, p1y);
      }
    }
    ctx.lineWidth = Math.max(1, 2 * Math.min(1, G.scale * 3));
    paths.forEach((p, k) => { ctx.strokeStyle = RAY_COLORS[k]; ctx.stroke(p); });
  }
  function drawRobots() {
    const r = BODY_R * G.scale, P = V.poses, heads = new Path2D();
    for (let i = 0; i < V.n; i++) {
      const [px, py] = toPx(P[3 * i], P[3 * i + 1]), h = P[3 * i + 2];
      ctx.beginPath(); ctx.arc(px, py, r, 0, 2 * Math.PI);
      ctx.fillStyle = colors[i]; ctx.fill();
      ctx.strokeStyle = rimColors[i]; ctx.lineWidth = Math.max(1, Math.min(2, r / 6)); ctx.stroke();
      heads.moveTo(px, py); heads.lineTo(px + 0.85 * r * Math.cos(h), py - 0.85 * r * Math.sin(h));
    }
    ctx.strokeStyle = "#fff"; ctx.lineWidth = Math.max(1, r * 0.18); ctx.lineCap = "round";
    ctx.stroke(heads); ctx.lineCap = "butt";
    drawRobotLabels(r, P);
    if (V.selected !== null && V.selected < V.n) {
      const i = V.selected, [px, py] = toPx(P[3 * i], P[3 * i + 1]);
      ctx.setLineDash([5, 4]); ctx.strokeStyle = "rgb(20,20,20)"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.arc(px, py, r + Math.max(4, 8 * G.scale), 0, 2 * Math.PI); ctx.stroke();
      ctx.setLineDash([]);
    }
  }
  function drawRobotLabels(r, P) { // each robot's id under it, dark on a light halo
    const size = Math.round(Math.max(11, Math.min(16, r / 2.2)));
    ctx.font = `bold ${size}px system-ui, sans-serif`; ctx.textAlign = "center"; ctx.textBaseline = "top";
    ctx.lineJoin = "round"; ctx.lineWidth = 3; ctx.strokeStyle = "rgba(255,255,255,0.9)";
    G.labels = [];
    for (let i = 0; i < V.n; i++) {
      const ring = i === V.selected ? Math.max(4, 8 * G.scale) + 2 : 0; // (clear of the selection ring)
      const [px, py] = toPx(P[3 * i], P[3 * i + 1]), ly = py + r + 2 + ring;
      ctx.strokeText(String(i), px, ly); ctx.fillStyle = "rgb(25,25,25)"; ctx.fillText(String(i), px, ly);
      G.labels.push([px, ly + size / 2]);
    }
    ctx.textAlign = "start";
  }
  function drawObjects(lifted) { // movable objects in their grey levels; held high: over the robots
    const objs = V.scene.objects || [], P = V.objects;
    if (!objs.length || !P) return;
    objs.forEach((o, k) => {
      const x = P[4 * k], y = P[4 * k + 1], z = P[4 * k + 2], h = P[4 * k + 3];
      if ((z - o.height / 2 > BODY_H) !== lifted) return;
      drawObjectShape(o, x, y, h);
    });
  }
  function drawObjectShape(o, x, y, h) { // o: {shape, size: [r] or [x, y], grey}
    const g = o.grey, [px, py] = toPx(x, y);
    ctx.fillStyle = `rgb(${g},${g},${g})`; ctx.strokeStyle = g > 90 ? "rgb(30,30,30)" : "rgb(200,200,200)";
    ctx.lineWidth = 1; ctx.beginPath();
    if (o.shape === "cylinder") ctx.arc(px, py, o.size[0] * G.scale, 0, 2 * Math.PI);
    else {
      const hx = o.size[0] / 2, hy = o.size[1] / 2, c = Math.cos(h), s = Math.sin(h);
      [[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]].forEach(([a, b], j) => {
        const [qx, qy] = toPx(x + c * a - s * b, y + s * a + c * b);
        j ? ctx.lineTo(qx, qy) : ctx.moveTo(qx, qy);
      });
      ctx.closePath();
    }
    ctx.fill(); ctx.stroke();
  }
  const objectSize = (o) => (o.shape === "cylinder" ? [o.radius] : o.size); // a draft's object
  function drawGhost(i, x, y) {
    const [px, py] = toPx(x, y);
    ctx.globalAlpha = 0.45; ctx.beginPath(); ctx.arc(px, py, BODY_R * G.scale, 0, 2 * Math.PI);
    ctx.fillStyle = colors[i]; ctx.fill(); ctx.globalAlpha = 1;
  }

  // ------------------------------------------------------------------ the frame loop
  function loop(now) {
    requestAnimationFrame(loop);
    if (V.mode === "playback" && !V.editing) playbackAdvance(now);
    const running = V.mode === "live" && V.connected && !V.paused && !V.ended && !V.editing;
    if (!V.dirty && !running && !(V.mode === "playback" && PB.playing)) return;
    const t0 = performance.now();
    draw();
    if (V.selected !== null && !V.editing) updatePanel();
    const t1 = performance.now();
    stats.frames++;
    stats.drawMs.push(t1 - t0);
    if (stats.drawMs.length > 5000) stats.drawMs.shift();
    if (V.seq !== V.drawnSeq && V.mode === "live") {
      stats.states++;
      stats.latencyMs.push((performance.timeOrigin + t1) - V.stamp * 1000);
      if (stats.latencyMs.length > 5000) stats.latencyMs.shift();
      V.drawnSeq = V.seq;
    }
    V.dirty = false;
  }

  // ------------------------------------------------------------------ scene
  function setScene(scene, live) {
    V.scene = scene; V.n = scene.robots.length; V.title = scene.name;
    makeColors(V.n);
    const n = V.n;
    V.poses = new Float32Array(3 * n);
    scene.robots.forEach((r, i) => { V.poses[3 * i] = r.start[0]; V.poses[3 * i + 1] = r.start[1]; V.poses[3 * i + 2] = (r.start[2] * Math.PI) / 180; });
    V.startPoses = V.poses.slice();
    V.objects = new Float32Array(4 * (scene.objects || []).length);
    (scene.objects || []).forEach((o, k) => { V.objects.set([o.start[0], o.start[1], o.height / 2, (o.start[2] * Math.PI) / 180], 4 * k); });
    V.startObjects = V.objects.slice();
    V.prox = new Uint16Array(8 * n); V.amb = new Uint16Array(8 * n);
    V.enc = new Int32Array(2 * n); V.speeds = new Float32Array(2 * n); V.held = new Uint8Array(n);
    V.goals = scene.robots.map((r) => (r.goal ? [r.goal[0], r.goal[1]] : null));
    V.waypoints = new Array(n).fill(null);
    V.paths = (live && live.paths) || [...Array(n)].map(() => []);
    V.trails = (live && live.trails) || scene.robots.map((r) => [[r.start[0], r.start[1]]]);
    if (live && live.goals) V.goals = live.goals;
    if (live && live.planner) onPlanner(live.planner);
    $("title").textContent = scene.name;
    document.title = `khsim view: ${scene.name}`;
    layout();
  }

  // ------------------------------------------------------------------ live: the socket
  function connect() {
    if (!TOKEN) { showMessage("this address has no session token: open the URL that khsim printed (it ends in ?token=...)"); return; }
    ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws?token=${encodeURIComponent(TOKEN)}`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { V.connected = true; };
    ws.onmessage = (e) => (typeof e.data === "string" ? onText(JSON.parse(e.data)) : onFrame(e.data));
    ws.onclose = (e) => {
      V.connected = false;
      if (V.mode !== "live") return;
      setBadge(V.ended ? `ended: ${V.ended}` : "connection lost", V.ended ? "ended" : "lost");
      if (!V.ended && e.code !== 1001) setTimeout(connect, 2000);
      V.dirty = true;
    };
  }
  function send(msg) {
    if (!ws || ws.readyState !== WebSocket.OPEN) { toast("not connected"); return; }
    msg.id = nextId++;
    ws.send(JSON.stringify(msg));
  }
  function onText(m) {
    if (m.type === "hello") onHello(m);
    else if (m.type === "status") onStatus(m);
    else if (m.type === "events") { m.events.forEach(addEvent); trimEvents(); }
    else if (m.type === "planner") onPlanner(m);
    else if (m.type === "serial") { if (m.robot === V.selected) { V.serial = m.lines; showSerial(); } }
    else if (m.type === "reply") onReply(m);
  }
  function onHello(m) {
    setBody(m.body); setPalette(m.palette);
    V.mode = m.mode; V.caps = m.capabilities || {}; V.note = m.note || "";
    V.controllers = m.controllers || [];
    $("note").textContent = V.note;
    if (m.mode === "playback") { startPlayback(); return; }
    if (m.mode === "edit") { setScene(m.scene); enterEdit(true); setBadge("edit", "paused"); return; }
    setScene(m.scene, m.live);
    $("events").textContent = "";
    V.events = []; V.rows = [];
    ((m.live && m.live.events) || []).forEach(addEvent);
    trimEvents();
    if (m.status) onStatus(m.status);
    if (V.selected !== null) send({ op: "select", robot: V.selected });
  }
  function onFrame(buf) {
    const dv = new DataView(buf);
    if (dv.getUint8(0) !== 1) return;
    const flags = dv.getUint8(1), n = dv.getUint16(2, true);
    if (n !== V.n) return;
    let o = 24;
    V.seq = dv.getUint32(4, true); V.t = dv.getFloat64(8, true); V.stamp = dv.getFloat64(16, true);
    V.poses = new Float32Array(buf, o, 3 * n); o += 12 * n;
    V.prox = new Uint16Array(buf, o, 8 * n); o += 16 * n;
    V.amb = new Uint16Array(buf, o, 8 * n); o += 16 * n;
    V.enc = new Int32Array(buf, o, 2 * n); o += 8 * n;
    V.speeds = new Float32Array(buf, o, 2 * n); o += 8 * n;
    V.held = new Uint8Array(buf, o, n); o += n;
    const k = V.scene && V.scene.objects ? V.scene.objects.length : 0;
    if (k && buf.byteLength >= o + ((4 - (o % 4)) % 4) + 16 * k) { o += (4 - (o % 4)) % 4; V.objects = new Float32Array(buf, o, 4 * k); }
    V.paused = (flags & 1) === 1;
    showIdle();
    addTrailPoints();
    const now = performance.now();
    V.rtf.push([now, V.t]);
    while (V.rtf.length > 2 && now - V.rtf[0][0] > 1000) V.rtf.shift();
    showClock();
    V.dirty = true;
  }
  function onStatus(m) {
    V.controller = m.controller || null;
    V.paused = !!m.paused; V.speed = m.speed === undefined ? null : m.speed;
    V.stepUnit = m.step_unit || "tick";
    if (m.ended) V.ended = m.ended;
    $("speed").textContent = V.caps.speed ? `speed ${V.speed === null ? "max" : `x${fmt(V.speed)}`}` : "";
    if (V.ended) setBadge(`ended: ${V.ended}`, "ended");
    else if (V.paused) setBadge("paused", "paused");
    else setBadge(idle() ? "idle: nobody drives" : "running", idle() ? "idle" : "running");
    showIdle();
    V.dirty = true;
  }
  // An idle served table: no program holds any robot's link and no built-in controller
  // runs, so the robots stand still; the page says so and offers the built-in ones.
  function idle() {
    return V.mode === "live" && !V.ended && V.controllers && V.controllers.length > 0 &&
      !V.controller && V.n > 0 && V.held.length === V.n && V.held.every((h) => !h);
  }
  function placeIdle() { // in the legend's strip, under the legend: never over the table
    const box = $("idle"), L = G.legend;
    box.classList.toggle("strip", !!L);
    if (L) { box.style.left = `${L.x}px`; box.style.top = `${L.y + (G.legendH || 0) + 10}px`; box.style.width = `${L.w}px`; }
    else { box.style.left = "50%"; box.style.top = "10px"; box.style.width = "300px"; }
  }
  const CONTROLLER_TEXT = {
    wander: ["Wander", "every robot steers itself clear of walls, obstacles and the others"],
    planner: ["Plan to the goals", "the IPSO-IGSA planner drives every robot to its goal"],
  };
  let idleKey = "";
  function showIdle() {
    const box = $("idle"), on = idle() && !V.editing;
    const running = V.mode === "live" && !V.ended && V.controller && !V.editing;
    const key = `${on}|${running ? V.controller : ""}`;
    if (key === idleKey) return;
    idleKey = key;
    const badge = $("run-state");
    if (on && badge.textContent === "running") setBadge("idle: nobody drives", "idle");
    if (!on && badge.textContent.startsWith("idle")) setBadge(V.paused ? "paused" : "running", V.paused ? "paused" : "running");
    box.hidden = !(on || running);
    box.classList.toggle("running", !!running);
    placeIdle();
    const text = $("idle-text"), buttons = $("idle-buttons");
    buttons.textContent = "";
    if (running) {
      text.textContent = `${V.controller} drives the robots (started from this page)`;
      const b = document.createElement("button"); b.textContent = "Stop"; b.id = "idle-stop";
      b.onclick = () => send({ op: "stop" }); buttons.appendChild(b);
      return;
    }
    if (!on) return;
    text.textContent = "Idle: nobody drives these robots (no program holds their serial links). Start a built-in controller, or connect your own program to the ports khsim printed.";
    for (const name of V.controllers) {
      const [label, title] = CONTROLLER_TEXT[name] || [name, name];
      const b = document.createElement("button"); b.textContent = label; b.title = title;
      b.dataset.controller = name; b.onclick = () => send({ op: "start", controller: name });
      buttons.appendChild(b);
    }
  }
  function onPlanner(m) {
    if (m.waypoints) V.waypoints = m.waypoints;
    if (m.step !== undefined) $("note").textContent = `planner step ${m.step} (${m.optimiser || ""})${V.note ? " | " + V.note : ""}`;
    V.dirty = true;
  }
  function onReply(m) {
    if (!m.ok) toast(m.error);
    else if (m.note) toast(m.note);
    if (m.op === "goal" && m.ok && pendingGoal) { V.goals[pendingGoal[0]] = pendingGoal.slice(1); pendingGoal = null; V.dirty = true; }
  }
  // The events list in plain words: one row per happening, not per protocol line. A run
  // of key presses driving one robot is one row; the same event for several robots at
  // once (six clients connecting) is one row naming them; rows say how many they hold.
  const MERGE_S = 2.0; // events this close (s) may share a row
  const KIND_WORDS = {
    client_connected: "connected", client_disconnected: "let go", drive: "by hand",
    teleport: "moved", goal: "goal", goal_reached: "arrived", safety_stop: "safety stop",
    protocol_error: "bad command", paused: "paused", resumed: "resumed", stepped: "stepped",
    speedup: "speed", controller: "controller", applied: "edits", yield: "yield",
  };
  function robotsText(robots) {
    const ids = [...robots].sort((a, b) => a - b);
    if (ids.length === 1) return `robot ${ids[0]}`;
    const consecutive = ids.every((v, k) => k === 0 || v === ids[k - 1] + 1);
    return `robots ${consecutive && ids.length > 2 ? `${ids[0]}-${ids[ids.length - 1]}` : ids.join(", ")}`;
  }
  function plainWords(row) {
    const e = row.first, who = row.robots.size ? robotsText(row.robots) : "";
    if (e.kind === "client_connected") return `a program took the serial link of ${who}`;
    if (e.kind === "client_disconnected") return `a program let go of the serial link of ${who}`;
    if (e.kind === "drive") {
      const [l, r] = row.drive;
      const now = l === 0 && r === 0 ? "now stopped" : `now left ${l}, right ${r} speed units`;
      return `${who} driven by hand (${plural(row.presses, "key press", "key presses")}, ${now})`;
    }
    if (e.kind === "protocol_error") return `${who} was sent a command it did not understand: ${e.text}`;
    return `${who ? who + " " : ""}${e.text}`;
  }
  function driveOf(e) { const m = /D,(-?\d+),(-?\d+)/.exec(e.text); return m ? [+m[1], +m[2]] : [0, 0]; }
  function sameRow(row, e) {
    if (!row || row.kind !== e.kind || e.t - row.t1 > MERGE_S) return false;
    if (e.kind === "drive") return row.robots.has(e.robot);
    if (e.robot === null) return row.first.text === e.text && row.robots.size === 0;
    return row.first.text === e.text && !row.robots.has(e.robot);
  }
  function addEvent(e) {
    V.events.push(e);
    if (e.kind === "goal" && e.robot !== null) {
      const m = /\(([-\d.]+), ([-\d.]+)\)/.exec(e.text);
      if (m && V.mode === "live") V.goals[e.robot] = [parseFloat(m[1]), parseFloat(m[2])];
    }
    const last = V.rows[V.rows.length - 1];
    if (sameRow(last, e)) {
      last.count++; last.t1 = e.t; if (e.robot !== null) last.robots.add(e.robot);
      if (e.kind === "drive") { last.drive = driveOf(e); last.presses += last.drive.some((v) => v !== 0); }
      fillRow(last);
      return;
    }
    const row = { kind: e.kind, first: e, t0: e.t, t1: e.t, count: 1, robots: new Set(e.robot === null ? [] : [e.robot]), drive: e.kind === "drive" ? driveOf(e) : null };
    row.presses = row.drive && row.drive.some((v) => v !== 0) ? 1 : 0;
    row.li = document.createElement("li");
    row.li.innerHTML = `<span class="t"></span><span class="k"></span><span class="x"></span>`;
    row.li.dataset.t = e.t;
    row.li.onclick = () => { if (V.mode === "playback") seek(row.t0); if (row.robots.size === 1) select([...row.robots][0]); };
    V.rows.push(row);
    fillRow(row);
    const list = $("events");
    if (V.mode === "playback") list.appendChild(row.li); else list.insertBefore(row.li, list.firstChild);
  }
  function fillRow(row) {
    const [t, k, x] = row.li.children;
    t.textContent = `${row.t0.toFixed(2)} s`;
    k.textContent = KIND_WORDS[row.kind] || row.kind.replace(/_/g, " ");
    const repeats = row.kind !== "drive" && row.count > Math.max(1, row.robots.size);
    x.textContent = plainWords(row) + (repeats ? ` (x${row.count})` : "");
    row.li.title = `${row.first.kind}${row.count > 1 ? `, ${row.count} events, ${row.t0.toFixed(2)}-${row.t1.toFixed(2)} s` : ""}`;
  }
  function trimEvents() {
    const list = $("events");
    if (V.mode === "live") while (list.children.length > 300) { list.removeChild(list.lastChild); V.rows.shift(); }
  }
  // Playback: the rows after the playhead are dimmed; the last one before it is marked
  // and scrolled into the list's view.
  function followPlayhead(t) {
    let current = null;
    for (const row of V.rows) {
      const future = row.t0 > t + 1e-9;
      row.li.classList.toggle("future", future);
      row.li.classList.remove("current");
      if (!future) current = row;
    }
    if (!current) { $("events").scrollTop = 0; return; }
    current.li.classList.add("current");
    const list = $("events"), top = current.li.offsetTop; // (the list is the offset parent)
    if (top < list.scrollTop || top + current.li.offsetHeight > list.scrollTop + list.clientHeight)
      list.scrollTop = Math.max(0, top - list.clientHeight / 2);
  }

  // ------------------------------------------------------------------ top bar and panel
  const fmt = (x) => (x >= 10 || Number.isInteger(x) ? x.toFixed(0) : x.toFixed(2).replace(/0$/, ""));
  function setBadge(text, cls) { const b = $("run-state"); b.textContent = text; b.className = `badge ${cls}`; }
  function showClock() {
    $("clock").textContent = `t = ${V.t.toFixed(2)} s`;
    if (V.mode === "live" && V.rtf.length >= 2) {
      const [w0, t0] = V.rtf[0], [w1, t1] = V.rtf[V.rtf.length - 1];
      $("rtf").textContent = w1 - w0 > 200 ? `${((t1 - t0) / ((w1 - w0) / 1000)).toFixed(2)}x real time` : "-";
    }
  }
  function toast(text) {
    const t = $("toast");
    t.textContent = text; t.hidden = false;
    clearTimeout(toast.timer);
    toast.timer = setTimeout(() => { t.hidden = true; }, 3500);
  }
  function showMessage(text) { const m = $("message"); m.textContent = text; m.hidden = !text; }
  function select(i) {
    V.selected = i; V.serial = []; V.dirty = true;
    if (V.mode === "live") send({ op: "select", robot: i });
    if (i === null) { $("robot-title").textContent = "click a robot"; $("link-note").textContent = ""; $("serial").textContent = ""; return; }
    $("robot-title").textContent = `robot ${i}`;
    $("robot-title").style.color = colors[i];
    if (V.mode === "playback") { drawHistoryLines(); showSerial(); }
    updatePanel();
  }
  function updatePanel() {
    const i = V.selected;
    if (i === null || i >= V.n) return;
    drawBars(i);
    const p = V.poses;
    $("n-pose").textContent = `(${p[3 * i].toFixed(1)}, ${p[3 * i + 1].toFixed(1)}) mm, ${((p[3 * i + 2] * 180) / Math.PI).toFixed(1)} deg`;
    $("n-enc").textContent = `${V.enc[2 * i]}, ${V.enc[2 * i + 1]}`;
    $("n-speed").textContent = `${V.speeds[2 * i].toFixed(1)}, ${V.speeds[2 * i + 1].toFixed(1)} mm/s`;
    let note = "";
    if (V.mode === "live") {
      if (V.held[i]) note = `a client holds robot ${i}'s link: the keys do not drive it`;
      else if (!V.caps.drive) note = "";
      else note = "arrows / WASD drive it";
    }
    $("link-note").textContent = note;
    if (V.mode === "playback") { drawHistoryCursor(); showSerial(); }
  }
  // The IR readings on a log scale (40-150, an ordinary reading, is as plain as 1000),
  // with ticks, units and each sensor's direction; the ambient light on a linear one.
  const IR_MAX = 1023, AMB_MAX = 520;
  const logY = (v) => Math.log10(1 + Math.max(0, v)) / Math.log10(1 + IR_MAX);
  function drawBars(i) {
    const cv = $("bars"), c = cv.getContext("2d"), w = cv.width, h = cv.height;
    const left = 34, right = w - 4, bw = (right - left) / 8;
    const ir = { top: 24, bottom: 102 }, amb = { top: 148, bottom: 188 };
    c.fillStyle = "rgb(20,22,26)"; c.fillRect(0, 0, w, h);
    c.font = "11px system-ui, sans-serif"; c.textBaseline = "middle";
    c.fillStyle = "#ccc"; c.textAlign = "left";
    c.fillText("IR proximity (raw 0-1023, log scale)", 2, 9);
    c.fillText("ambient light (raw: 0 bright ... 500 dark)", 2, amb.top - 12);
    const axis = (box, ticks, y) => {
      c.font = "10px system-ui, sans-serif"; c.textAlign = "right";
      for (const t of ticks) {
        const py = box.bottom - (box.bottom - box.top) * y(t);
        c.strokeStyle = "#3a3f46"; c.lineWidth = 1; c.beginPath(); c.moveTo(left, py + 0.5); c.lineTo(right, py + 0.5); c.stroke();
        c.fillStyle = "#999"; c.fillText(String(t), left - 4, py);
      }
    };
    axis(ir, [10, 100, 1000], logY); // (0 is the axis itself)
    axis(amb, [250, 500], (v) => v / AMB_MAX);
    G.bars = []; G.barLabels = [];
    c.textAlign = "center";
    for (let k = 0; k < 8; k++) {
      const v = V.prox[8 * i + k], a = V.amb[8 * i + k], x = left + k * bw;
      const lvl = Math.min(RAY_LEVELS - 1, Math.floor((v / IR_MAX) * RAY_LEVELS));
      const ih = (ir.bottom - ir.top) * logY(Math.min(v, IR_MAX));
      c.fillStyle = v > 0 ? RAY_COLORS[Math.max(1, lvl)] : RAY_COLORS[0];
      c.fillRect(x + 2, ir.bottom - ih, bw - 4, ih);
      const ah = ((amb.bottom - amb.top) * Math.min(a, AMB_MAX)) / AMB_MAX;
      c.fillStyle = "rgb(245,197,66)"; c.fillRect(x + 2, amb.bottom - ah, bw - 4, ah);
      c.font = "10px system-ui, sans-serif"; c.fillStyle = "#eee";
      c.fillText(String(v), x + bw / 2, Math.max(ir.top - 6, ir.bottom - ih - 6));
      c.fillText(String(a), x + bw / 2, amb.bottom + 8);
      const [num, dir] = IR_NAMES[k].split(" ");
      c.fillStyle = "#aaa"; c.fillText(num, x + bw / 2, ir.bottom + 9); c.fillText(dir, x + bw / 2, ir.bottom + 20);
      G.bars.push({ k, v, a, x: x + 2, w: bw - 4, top: ir.bottom - ih, bottom: ir.bottom, chart: ir.bottom - ir.top });
    }
    c.textAlign = "left"; c.font = "10px system-ui, sans-serif"; c.fillStyle = "#888";
    c.textAlign = "right"; c.fillText("no.", left - 4, ir.bottom + 9); c.fillText("looks", left - 4, ir.bottom + 20);
    G.barLabels.push({ text: "ambient light", x: 2, w: c.measureText("ambient light (raw: 0 bright ... 500 dark)").width, y: amb.top - 12 });
    G.barsBox = { left, right, ir, amb };
  }
  function showSerial() {
    const pre = $("serial");
    let lines = V.serial;
    if (V.mode === "playback") lines = playbackSerial(V.selected);
    pre.textContent = "";
    for (const [t, dir, text] of lines.slice(-12)) {
      const span = document.createElement("span");
      span.className = dir; span.textContent = `${t.toFixed(2)} ${dir === "rx" ? ">" : "<"} ${text}\n`;
      pre.appendChild(span);
    }
  }

  // ------------------------------------------------------------------ live input
  let drag = null, pendingGoal = null;
  const driveKeys = new Set();
  function hitRobot(x, y) {
    let best = null, bestD = (BODY_R + 6) ** 2;
    for (let i = 0; i < V.n; i++) {
      const d = (V.poses[3 * i] - x) ** 2 + (V.poses[3 * i + 1] - y) ** 2;
      if (d <= bestD) { best = i; bestD = d; }
    }
    return best;
  }
  function mouseMm(e) { const r = canvas.getBoundingClientRect(); return toMm(e.clientX - r.left, e.clientY - r.top); }
  canvas.addEventListener("mousedown", (e) => {
    if (e.button !== 0) return;
    const [x, y] = mouseMm(e);
    if (V.editing) { editDown(x, y, e); return; }
    const i = hitRobot(x, y);
    drag = i === null ? null : { robot: i, x, y, sx: e.clientX, sy: e.clientY, moved: false };
    if (i === null) select(null);
  });
  window.addEventListener("mousemove", (e) => {
    const [x, y] = mouseMm(e);
    if (V.editing) { editMove(x, y, e); return; }
    if (!drag) return;
    if (Math.hypot(e.clientX - drag.sx, e.clientY - drag.sy) > 4) drag.moved = true;
    drag.x = x; drag.y = y; V.dirty = true;
  });
  window.addEventListener("mouseup", (e) => {
    if (V.editing) { editUp(...mouseMm(e), e); return; }
    if (!drag) return;
    const d = drag; drag = null; V.dirty = true;
    if (!d.moved) { select(d.robot); return; }
    if (V.mode !== "live") return;
    if (!V.caps.teleport) { toast("teleport is not available in this run"); return; }
    send({ op: "teleport", robot: d.robot, x: d.x, y: d.y, heading: V.poses[3 * d.robot + 2] });
  });
  canvas.addEventListener("contextmenu", (e) => {
    e.preventDefault();
    if (V.editing || V.mode !== "live") return;
    const [x, y] = mouseMm(e);
    if (V.selected === null) { toast("select a robot first (click it), then right-click its goal"); return; }
    pendingGoal = [V.selected, x, y];
    send({ op: "goal", robot: V.selected, x, y });
  });
  canvas.addEventListener("dblclick", (e) => { if (V.editing) editDouble(); });
  function typing(e) { const t = e.target; return t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA"); }
  const KEYMAP = { ArrowUp: "up", ArrowDown: "down", ArrowLeft: "left", ArrowRight: "right", w: "up", s: "down", a: "left", d: "right", W: "up", S: "down", A: "left", D: "right" };
  window.addEventListener("keydown", (e) => {
    if (typing(e) || e.ctrlKey || e.metaKey || e.altKey) return;
    const k = e.key;
    if (k === "?") { $("help").hidden = !$("help").hidden; return; }
    if (k === "Escape") { $("help").hidden = true; if (V.editing) editEscape(); else select(null); return; }
    if ((k === "e" || k === "E") && V.mode !== "edit") { toggleEdit(); return; }
    if (V.editing) { editKey(e); return; }
    if (V.mode === "playback") { playbackKey(e); return; }
    if (k === " ") { e.preventDefault(); control(V.paused ? "resume" : "pause"); }
    else if (k === ".") control("step");
    else if (k === "+" || k === "=") changeSpeed(1);
    else if (k === "-" || k === "_") changeSpeed(-1);
    else if (KEYMAP[k]) { e.preventDefault(); if (!e.repeat) { driveKeys.add(KEYMAP[k]); driveSend(); } }
  });
  window.addEventListener("keyup", (e) => { if (KEYMAP[e.key] && driveKeys.delete(KEYMAP[e.key])) driveSend(); });
  window.addEventListener("blur", () => { if (driveKeys.size) { driveKeys.clear(); driveSend(); } });
  function control(op) {
    if (!V.caps[op === "resume" ? "pause" : op]) { toast(`${op}: not available here (${V.note})`); return; }
    send(op === "step" ? { op, n: 1 } : { op });
  }
  function changeSpeed(dir) {
    if (!V.caps.speed) { toast(`speed: not available here (${V.note})`); return; }
    const cur = V.speed === null ? Infinity : V.speed;
    let idx = SPEEDS.findIndex((s) => (s === null ? Infinity : s) >= cur - 1e-9);
    if (idx < 0) idx = SPEEDS.length - 1;
    const next = Math.max(0, Math.min(SPEEDS.length - 1, idx + dir));
    send({ op: "speed", speed: SPEEDS[next] });
  }
  let lastDrive = "0,0";
  function driveSend() {
    if (V.selected === null) { if (driveKeys.size) toast("select a robot first (click it)"); return; }
    const f = (driveKeys.has("up") ? 1 : 0) - (driveKeys.has("down") ? 1 : 0);
    const turn = (driveKeys.has("left") ? 1 : 0) - (driveKeys.has("right") ? 1 : 0);
    let l, r;
    if (f) { l = DRIVE * f - (DRIVE / 2) * turn; r = DRIVE * f + (DRIVE / 2) * turn; }
    else { l = -DRIVE * 0.6 * turn; r = DRIVE * 0.6 * turn; }
    l = Math.round(l); r = Math.round(r);
    const key = `${l},${r}`;
    if (key === lastDrive) return;
    lastDrive = key;
    if (!V.caps.drive) { if (driveKeys.size) toast(`drive: not available here (${V.note})`); return; }
    if (V.held[V.selected]) { if (driveKeys.size) toast(`a client holds robot ${V.selected}'s link`); return; }
    send({ op: "drive", robot: V.selected, left: l, right: r });
  }

  // ------------------------------------------------------------------ edit mode
  const E = { draft: null, scene: null, tool: "move", poly: null, hover: null, moving: null, sel: null, busy: false, toml: "", error: null, onlyEdit: false };
  function draftFromScene(s) { // (numbers at 0.1 mm, as the server saves them)
    const P = (p) => p.map(round1);
    return {
      name: s.name, description: s.description || "",
      arena: { width: round1(s.width), height: round1(s.height) },
      obstacle: s.obstacles.map((o) => ({ polygon: o.polygon.map(P), height: round1(o.height) })),
      robot: s.robots.map((r) => ({
        start: P(r.start), ...(r.goal ? { goal: P(r.goal) } : {}),
        ...(r.turrets && r.turrets.length ? { turret: [...r.turrets] } : {}),
      })),
      light: (s.lights || []).map((l) => ({ position: P(l.position), height: round1(l.height) })),
      // movable objects: drawn, moved (Move tool) and deleted in edit mode; their other values kept
      object: (s.objects || []).map((o) => ({
        shape: o.shape, ...(o.shape === "cylinder" ? { radius: o.size[0] } : { size: [...o.size] }),
        height: o.height, mass: o.mass, grey: o.grey, resistivity: o.resistivity, start: P(o.start),
      })),
    };
  }
  function sceneFromDraft(d) {
    return {
      name: d.name, width: d.arena.width, height: d.arena.height,
      obstacles: d.obstacle, robots: d.robot, lights: d.light.map((l) => ({ position: l.position, height: l.height })),
      objects: (d.object || []).map((o) => ({ ...o, size: o.shape === "cylinder" ? [o.radius] : o.size })),
    };
  }
  const clone = (d) => JSON.parse(JSON.stringify(d));
  const round1 = (v) => Math.round(v * 10) / 10;
  // The description follows the table (its counts) until the user writes one.
  function autoDescription(d) {
    const counts = `${plural(d.obstacle.length, "obstacle")}, ${plural(d.robot.length, "robot")}, ${plural(d.light.length, "lamp")}`;
    return E.origin && E.origin.name && !E.onlyEdit ? `${counts}; edited in khsim view from ${E.origin.name}` : counts;
  }
  function toggleEdit() { if (V.editing) leaveEdit(); else enterEdit(false); }
  function enterEdit(only) {
    E.onlyEdit = only;
    if (!E.draft) {
      E.draft = draftFromScene(V.scene);
      E.origin = { name: V.scene.name, description: V.scene.description || "" };
      E.descAuto = true;
      if (!only) E.draft.name = `${V.scene.name}-edited`.slice(0, 80); // a new scenario, not the old one
      E.applied = JSON.stringify(E.draft);
    }
    V.editing = true;
    E.scene = sceneFromDraft(E.draft);
    makeColors(Math.max(V.n, E.draft.robot.length));
    $("edit-panel").hidden = false; $("robot-panel").hidden = true;
    $("edit-toggle").classList.add("on");
    if (only) $("edit-toggle").hidden = true;
    $("timeline").hidden = true;
    $("ed-name").value = E.draft.name; $("ed-file").value = E.draft.name;
    $("ed-apply").hidden = V.mode !== "live";
    syncArenaInputs();
    layout();
    commit(E.draft);
  }
  function leaveEdit() {
    if (V.mode === "live" && E.draft && JSON.stringify(E.draft) !== E.applied)
      toast("the edits are kept in the draft (E brings it back); 'Apply to the running table' puts the robots where it has them");
    V.editing = false; E.poly = null;
    $("edit-panel").hidden = true; $("robot-panel").hidden = false; $("bubble").hidden = true;
    $("edit-toggle").classList.remove("on");
    if (V.mode === "playback") $("timeline").hidden = false;
    makeColors(V.n);
    layout();
  }
  function syncArenaInputs() { $("ed-width").value = E.draft.arena.width; $("ed-height").value = E.draft.arena.height; }
  async function postJSON(url, body) {
    const r = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json", ...TOKEN_HEADERS }, body: JSON.stringify(body) });
    if (!r.ok) return { ok: false, message: `${r.status}: ${await r.text()}`, field: "file" };
    return r.json();
  }
  async function commit(candidate) {
    if (E.busy) return false;
    E.busy = true;
    if (E.descAuto) candidate.description = autoDescription(candidate);
    let r;
    try { r = await postJSON("/api/check", { scenario: candidate }); }
    catch (err) { r = { ok: false, field: "file", message: `cannot reach the server: ${err}` }; }
    E.busy = false;
    const resized = candidate.arena.width !== E.draft.arena.width || candidate.arena.height !== E.draft.arena.height;
    if (r.ok) {
      E.draft = candidate; E.toml = r.toml; E.error = null;
      if (document.activeElement !== $("ed-desc")) $("ed-desc").value = candidate.description || "";
      $("bubble").hidden = true; $("arena-error").hidden = true;
      const s = $("ed-status");
      s.className = "ok";
      s.textContent = `valid: ${plural(candidate.obstacle.length, "obstacle")}, ${plural(candidate.robot.length, "robot")}, ${plural(candidate.light.length, "lamp")}`;
      const a = $("ed-download");
      if (a.href.startsWith("blob:")) URL.revokeObjectURL(a.href);
      a.href = URL.createObjectURL(new Blob([r.toml], { type: "application/toml" }));
      a.download = `${$("ed-file").value || "scenario"}.toml`;
    } else {
      showEditError(r, candidate);
    }
    E.scene = sceneFromDraft(E.draft);
    syncArenaInputs();
    makeColors(Math.max(V.n, E.draft.robot.length));
    if (resized) layout(); else { redrawBase(); V.dirty = true; }
    return r.ok;
  }
  function thingAt(d, field) { // where on the table the validator's field is
    const m = /^(obstacle|robot|light|object)\[(\d+)\](?:\.(\w+))?/.exec(field || "");
    if (!m) return null;
    const k = +m[2];
    if (m[1] === "obstacle" && d.obstacle[k]) {
      const p = d.obstacle[k].polygon;
      return { kind: "obstacle", index: k, xy: [p.reduce((a, q) => a + q[0], 0) / p.length, p.reduce((a, q) => a + q[1], 0) / p.length] };
    }
    if (m[1] === "robot" && d.robot[k]) {
      const goal = m[3] === "goal" && d.robot[k].goal;
      return { kind: goal ? "goal" : "robot", index: k, xy: goal ? d.robot[k].goal : d.robot[k].start };
    }
    if (m[1] === "light" && d.light[k]) return { kind: "light", index: k, xy: d.light[k].position };
    if (m[1] === "object" && d.object && d.object[k]) return { kind: "object", index: k, xy: d.object[k].start };
    return null;
  }
  function showEditError(r, candidate) {
    const s = $("ed-status");
    s.className = "bad";
    s.textContent = `refused: ${r.field ? r.field + ": " : ""}${r.reason || r.message}`;
    const thing = thingAt(candidate, r.field);
    E.error = thing ? { ...thing, candidate, until: performance.now() + 5000 } : null;
    const b = $("bubble");
    if (thing) {
      const [px, py] = toPx(thing.xy[0], thing.xy[1]);
      b.style.left = `${px}px`; b.style.top = `${py}px`;
      b.textContent = `${r.field}: ${r.reason || r.message}`; b.hidden = false;
      clearTimeout(showEditError.timer);
      showEditError.timer = setTimeout(() => { b.hidden = true; E.error = null; V.dirty = true; }, 5000);
    } else {
      b.hidden = true;
      const box = $("arena-error");
      box.textContent = `${r.field ? r.field + ": " : ""}${r.reason || r.message}`; box.hidden = false;
    }
  }
  function pointInPolygon(x, y, poly) {
    let inside = false;
    for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
      const [xi, yi] = poly[i], [xj, yj] = poly[j];
      if (yi > y !== yj > y && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
    }
    return inside;
  }
  function editHit(x, y) {
    const d = E.draft, near = (p, r) => (p[0] - x) ** 2 + (p[1] - y) ** 2 <= r * r;
    for (let k = d.robot.length - 1; k >= 0; k--) if (near(d.robot[k].start, BODY_R + 4)) return { kind: "robot", index: k };
    for (let k = d.robot.length - 1; k >= 0; k--) if (d.robot[k].goal && near(d.robot[k].goal, GOAL_R + 4)) return { kind: "goal", index: k };
    for (let k = d.light.length - 1; k >= 0; k--) if (near(d.light[k].position, LAMP_R * 2)) return { kind: "light", index: k };
    const objs = d.object || [];
    for (let k = objs.length - 1; k >= 0; k--) if (near(objs[k].start, Math.max(...objectSize(objs[k])) + 4)) return { kind: "object", index: k };
    for (let k = d.obstacle.length - 1; k >= 0; k--) if (pointInPolygon(x, y, d.obstacle[k].polygon)) return { kind: "obstacle", index: k };
    return null;
  }
  function editDown(x, y, e) {
    if (E.busy) return;
    x = round1(x); y = round1(y);
    const d = E.draft, tool = E.tool;
    if (tool === "move") {
      const hit = editHit(x, y);
      if (hit && hit.kind === "robot") E.sel = hit.index;
      E.moving = hit ? { ...hit, x0: x, y0: y, dx: 0, dy: 0 } : null;
    } else if (tool === "polygon") {
      if (!E.poly) E.poly = [];
      const first = E.poly[0];
      if (first && E.poly.length >= 3 && Math.hypot(...toPx(...first).map((v, k) => v - toPx(x, y)[k])) < 9) { closePolygon(); return; }
      E.poly.push([x, y]);
    } else if (tool === "robot") {
      const c = clone(d); c.robot.push({ start: [x, y, 0] });
      commit(c).then((ok) => { if (ok) E.sel = c.robot.length - 1; });
    } else if (tool === "goal") {
      if (E.sel === null || !d.robot[E.sel]) { toast("select a robot first (Move tool, click it)"); return; }
      const c = clone(d); c.robot[E.sel].goal = [x, y]; commit(c);
    } else if (tool === "lamp") {
      const c = clone(d); c.light.push({ position: [x, y], height: 50 }); commit(c);
    } else if (tool === "delete") {
      const hit = editHit(x, y);
      if (!hit) return;
      const c = clone(d);
      if (hit.kind === "robot") { c.robot.splice(hit.index, 1); E.sel = null; }
      else if (hit.kind === "goal") delete c.robot[hit.index].goal;
      else if (hit.kind === "light") c.light.splice(hit.index, 1);
      else if (hit.kind === "object") c.object.splice(hit.index, 1);
      else c.obstacle.splice(hit.index, 1);
      commit(c);
    }
    V.dirty = true;
  }
  function editMove(x, y) {
    E.hover = [x, y];
    if (E.moving) { E.moving.dx = x - E.moving.x0; E.moving.dy = y - E.moving.y0; }
    if (E.moving || E.poly) V.dirty = true;
  }
  function moved(d, m) {
    const c = clone(d), dx = round1(m.dx), dy = round1(m.dy), k = m.index;
    const shift = (p) => { p[0] = round1(p[0] + dx); p[1] = round1(p[1] + dy); };
    if (m.kind === "robot") shift(c.robot[k].start);
    else if (m.kind === "goal") shift(c.robot[k].goal);
    else if (m.kind === "light") shift(c.light[k].position);
    else if (m.kind === "object") shift(c.object[k].start);
    else c.obstacle[k].polygon.forEach(shift);
    return c;
  }
  function editUp() {
    const m = E.moving;
    E.moving = null;
    if (!m) return;
    if (Math.abs(m.dx) + Math.abs(m.dy) > 0.5) commit(moved(E.draft, m));
    V.dirty = true;
  }
  function closePolygon() {
    const pts = E.poly;
    E.poly = null;
    if (!pts || pts.length < 3) { toast("a polygon needs 3 vertices or more"); return; }
    const c = clone(E.draft); c.obstacle.push({ polygon: pts, height: 50 }); commit(c);
  }
  function editDouble() {
    if (E.tool === "polygon" && E.poly) {
      E.poly.pop(); // (the double-click's second click added a vertex)
      closePolygon();
    }
  }
  function editEscape() { if (E.poly) { E.poly = null; V.dirty = true; } else E.sel = null; }
  function editKey(e) {
    if (e.key === "Enter" && E.poly) closePolygon();
    else if ((e.key === "Delete" || e.key === "Backspace") && E.sel !== null) {
      const c = clone(E.draft); c.robot.splice(E.sel, 1); E.sel = null; commit(c);
    }
  }
  function drawDraft() {
    const d = E.moving ? moved(E.draft, E.moving) : E.draft;
    if (E.moving && E.moving.kind === "obstacle") { // the moved obstacle over the static layer
      polygonPath(ctx, d.obstacle[E.moving.index].polygon, 0, 0);
      ctx.fillStyle = "rgba(78,84,92,0.8)"; ctx.fill();
    }
    for (const o of d.object || []) drawObjectShape({ ...o, size: objectSize(o) }, o.start[0], o.start[1], (o.start[2] * Math.PI) / 180);
    const r = BODY_R * G.scale;
    d.robot.forEach((rb, i) => {
      if (rb.goal) {
        const [gx, gy] = toPx(rb.goal[0], rb.goal[1]);
        ctx.strokeStyle = colors[i]; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(gx, gy, GOAL_R * G.scale, 0, 2 * Math.PI); ctx.stroke();
      }
      const [px, py] = toPx(rb.start[0], rb.start[1]), h = (rb.start[2] * Math.PI) / 180;
      ctx.beginPath(); ctx.arc(px, py, r, 0, 2 * Math.PI); ctx.fillStyle = colors[i]; ctx.fill();
      ctx.strokeStyle = "#fff"; ctx.lineWidth = Math.max(1, r * 0.18); ctx.beginPath();
      ctx.moveTo(px, py); ctx.lineTo(px + 0.85 * r * Math.cos(h), py - 0.85 * r * Math.sin(h)); ctx.stroke();
      ctx.font = "bold 11px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "top";
      ctx.lineWidth = 3; ctx.strokeStyle = "rgba(255,255,255,0.9)"; ctx.strokeText(String(i), px, py + r + 2);
      ctx.fillStyle = "rgb(25,25,25)"; ctx.fillText(String(i), px, py + r + 2); ctx.textAlign = "start";
      if (i === E.sel) { ctx.setLineDash([5, 4]); ctx.strokeStyle = "#111"; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(px, py, r + 6, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]); }
    });
    if (E.moving && E.moving.kind === "light") drawLamp(ctx, d.light[E.moving.index].position);
    if (E.poly && E.poly.length) {
      ctx.strokeStyle = "rgb(31,119,180)"; ctx.lineWidth = 2; ctx.beginPath();
      E.poly.forEach(([x, y], k) => { const [px, py] = toPx(x, y); k ? ctx.lineTo(px, py) : ctx.moveTo(px, py); });
      if (E.hover) ctx.lineTo(...toPx(E.hover[0], E.hover[1]));
      ctx.stroke();
      for (const [x, y] of E.poly) { const [px, py] = toPx(x, y); ctx.fillStyle = "rgb(31,119,180)"; ctx.fillRect(px - 3, py - 3, 6, 6); }
    }
    if (E.error && performance.now() < E.error.until) { // the refused thing, in red
      const er = E.error, c = er.candidate;
      ctx.strokeStyle = "rgb(214,39,40)"; ctx.lineWidth = 3; ctx.setLineDash([6, 4]);
      if (er.kind === "obstacle") { polygonPath(ctx, c.obstacle[er.index].polygon, 0, 0); ctx.stroke(); }
      else { const [px, py] = toPx(er.xy[0], er.xy[1]); ctx.beginPath(); ctx.arc(px, py, (er.kind === "goal" ? GOAL_R : BODY_R) * G.scale + 4, 0, 2 * Math.PI); ctx.stroke(); }
      ctx.setLineDash([]);
      V.dirty = true;
    }
  }
  document.querySelectorAll("#tools button").forEach((b) => {
    b.onclick = () => {
      E.tool = b.dataset.tool; E.poly = null;
      document.querySelectorAll("#tools button").forEach((x) => x.classList.toggle("on", x === b));
      canvas.style.cursor = E.tool === "move" ? "default" : "crosshair";
    };
  });
  $("ed-width").onchange = $("ed-height").onchange = () => {
    const c = clone(E.draft);
    c.arena.width = parseFloat($("ed-width").value); c.arena.height = parseFloat($("ed-height").value);
    commit(c);
  };
  $("ed-name").onchange = () => { const c = clone(E.draft); c.name = $("ed-name").value; commit(c); };
  $("ed-desc").oninput = () => { E.descAuto = false; };
  $("ed-desc").onchange = () => { const c = clone(E.draft); c.description = $("ed-desc").value; commit(c); };
  // A message in words (never broken inside a word) and file paths (which may break anywhere).
  function showSaved(...parts) {
    const box = $("ed-saved");
    box.textContent = "";
    parts.forEach((p, k) => {
      const el = document.createElement(k % 2 ? "code" : "span");
      if (!(k % 2)) el.className = "msg";
      el.textContent = p; box.appendChild(el);
    });
  }
  $("ed-save").onclick = async () => {
    const r = await postJSON("/api/save", { scenario: E.draft, name: $("ed-file").value, overwrite: $("ed-overwrite").checked });
    if (r.ok) showSaved("saved to ", r.path, "; check it with khsim check, run it with khsim view and that file.");
    else showSaved(`not saved: ${r.message}`);
    if (!r.ok && r.field && r.field !== "file") showEditError(r, E.draft);
  };
  $("ed-apply").onclick = async () => {
    const r = await postJSON("/api/apply", { scenario: E.draft });
    if (!r.ok) {
      showSaved(`not applied: ${r.field && r.field !== "file" ? r.field + ": " + (r.reason || r.message) : r.message}`);
      if (r.field && r.field !== "file") showEditError(r, E.draft);
      return;
    }
    E.applied = JSON.stringify(E.draft);
    let text = `applied to the running table: ${r.applied.length ? r.applied.join(", ") : "nothing to change"}.`;
    if (r.not_applied.length) text += ` Not applied (a running world keeps them; save the draft and run that file): ${r.not_applied.join(", ")}.`;
    showSaved(text);
  };
  $("edit-toggle").onclick = toggleEdit;
  $("help-toggle").onclick = () => { $("help").hidden = !$("help").hidden; };

  // ------------------------------------------------------------------ playback
  const PB = { header: null, A: {}, t: 0, duration: 0, playing: false, last: 0, speed: 1, trailK: -1, kinds: [], perRobotSteps: [], perRobotSerial: [], historyImg: null };
  const TYPED = { "<f8": Float64Array, "<f4": Float32Array, "<u2": Uint16Array, "<i4": Int32Array, "|u1": Uint8Array, "<u4": Uint32Array };
  async function startPlayback() {
    V.mode = "playback";
    setBadge("loading", "paused");
    let buf;
    try { buf = await (await fetch("/api/timeline", { headers: TOKEN_HEADERS })).arrayBuffer(); }
    catch (err) { showMessage(`cannot load the recording: ${err}`); return; }
    const len = new DataView(buf).getUint32(0, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, len)));
    PB.header = header;
    for (const s of header.arrays || []) PB.A[s.name] = new TYPED[s.dtype](buf, s.offset, s.shape.reduce((a, b) => a * b, 1));
    if (!header.scene) { showMessage(header.error || "this recording has no scene"); setBadge("unreadable", "lost"); return; }
    setScene(header.scene);
    PB.duration = header.duration;
    const n = V.n;
    PB.perRobotSteps = [...Array(n)].map(() => []);
    for (const s of header.steps) if (s[1] < n) PB.perRobotSteps[s[1]].push(s);
    PB.perRobotSerial = [...Array(n)].map(() => []);
    for (const s of header.serial) if (s[1] < n) PB.perRobotSerial[s[1]].push([s[0], s[2], s[3]]);
    $("events").textContent = ""; V.events = []; V.rows = [];
    header.events.forEach(addEvent);
    PB.kinds = [...new Set(header.events.map((e) => e.kind))].sort();
    for (const k of PB.kinds) { const o = document.createElement("option"); o.value = k; o.textContent = k; $("pb-kind").appendChild(o); }
    const seekEl = $("pb-seek");
    seekEl.max = String(Math.max(PB.duration, 0.01)); seekEl.step = "any";
    $("timeline").hidden = false;
    $("history-box").hidden = false;
    $("edit-toggle").hidden = false;
    let note = `${header.path}: ${header.complete ? "complete" : "truncated (no footer: the writer was stopped)"}, ${PB.duration.toFixed(2)} s`;
    if (header.serial_total > header.serial.length) note += `, first ${header.serial.length} of ${header.serial_total} serial lines`;
    if (header.skipped_text) note += `; ${header.skipped_text}`;
    $("note").textContent = note;
    if (header.error) showMessage(header.error);
    if (!PB.A.poses_t || PB.A.poses_t.length === 0) showMessage((header.error ? header.error + "\n" : "") + "no poses recorded (a tapped link?): the robots stay at their starts");
    requestAnimationFrame(drawMarks);
    seek(0);
    setBadge("paused", "paused");
  }
  function index(times, t) { // last i with times[i] <= t, else -1
    let lo = 0, hi = times.length - 1, ans = -1;
    while (lo <= hi) { const mid = (lo + hi) >> 1; if (times[mid] <= t + 1e-9) { ans = mid; lo = mid + 1; } else hi = mid - 1; }
    return ans;
  }
  function row(name, width, t, fallback) {
    const times = PB.A[`${name}_t`], data = PB.A[name], n = V.n;
    if (!times) return fallback;
    const k = index(times, t);
    return k < 0 ? fallback : data.subarray(k * n * width, (k + 1) * n * width);
  }
  function seek(t) {
    PB.t = Math.max(0, Math.min(PB.duration, t));
    playbackApply();
  }
  function playbackApply() {
    const t = PB.t, n = V.n;
    V.t = t;
    V.poses = row("poses", 3, t, V.startPoses);
    V.prox = row("proximity", 8, t, new Uint16Array(8 * n));
    V.amb = row("ambient", 8, t, new Uint16Array(8 * n));
    V.enc = row("encoders", 2, t, new Int32Array(2 * n));
    V.speeds = row("speeds", 2, t, new Float32Array(2 * n));
    if (PB.A.objects_t) { const k = index(PB.A.objects_t, t), m = V.startObjects.length; V.objects = k < 0 ? V.startObjects : PB.A.objects.subarray(k * m, (k + 1) * m); }
    V.goals = V.scene.robots.map((r) => (r.goal ? [r.goal[0], r.goal[1]] : null));
    for (const e of PB.header.events) {
      if (e.t > t) break;
      const m = e.kind === "goal" && e.robot !== null && /\(([-\d.]+), ([-\d.]+)\)/.exec(e.text);
      if (m) V.goals[e.robot] = [parseFloat(m[1]), parseFloat(m[2])];
    }
    for (let i = 0; i < n; i++) {
      const steps = PB.perRobotSteps[i];
      let k = 0;
      while (k < steps.length && steps[k][0] <= t + 1e-9) k++;
      V.paths[i] = steps.slice(0, k).map((s) => [s[2], s[3]]);
      V.waypoints[i] = k ? [steps[k - 1][2], steps[k - 1][3]] : null;
    }
    playbackTrails();
    $("pb-seek").value = String(t);
    $("pb-time").textContent = `${t.toFixed(2)} / ${PB.duration.toFixed(2)} s`;
    $("clock").textContent = `t = ${t.toFixed(2)} s`;
    $("rtf").textContent = PB.playing ? "playing" : "stopped";
    showPlaybackSpeed();
    followPlayhead(t);
    if (V.selected !== null) updatePanel();
    V.dirty = true;
  }
  function playbackTrails() {
    const times = PB.A.poses_t;
    if (!times || V.editing) return;
    const k = index(times, PB.t), n = V.n, P = PB.A.poses;
    if (k < PB.trailK) { PB.trailK = -1; V.trails = []; redrawBase(); }
    if (k <= PB.trailK) return;
    const from = Math.max(0, PB.trailK), stride = Math.max(1, Math.floor((k - from) / 3000));
    bctx.lineWidth = 2.5; bctx.lineJoin = "round";
    for (let i = 0; i < n; i++) {
      bctx.strokeStyle = trailColors[i]; bctx.beginPath();
      for (let j = from; ; j = Math.min(k, j + stride)) {
        const [px, py] = toPx(P[(j * n + i) * 3], P[(j * n + i) * 3 + 1]);
        if (j === from) bctx.moveTo(px, py); else bctx.lineTo(px, py);
        if (j === k) break;
      }
      bctx.stroke();
    }
    PB.trailK = k;
  }
  function playbackAdvance(now) {
    if (!PB.playing) { PB.last = now; return; }
    const dt = (now - PB.last) / 1000;
    PB.last = now;
    PB.t = Math.min(PB.duration, PB.t + dt * PB.speed);
    if (PB.t >= PB.duration) { PB.playing = false; $("pb-play").innerHTML = "&#9654;"; setBadge("paused", "paused"); }
    playbackApply();
  }
  function setPlaying(on) {
    if (on && PB.t >= PB.duration) PB.t = 0;
    PB.playing = on; PB.last = performance.now();
    $("pb-play").innerHTML = on ? "&#10074;&#10074;" : "&#9654;";
    setBadge(on ? "playing" : "paused", on ? "running" : "paused");
    V.dirty = true;
  }
  function jumpEvent(dir) {
    const kind = $("pb-kind").value;
    const evs = PB.header.events.filter((e) => !kind || e.kind === kind);
    const t = PB.t;
    const e = dir > 0 ? evs.find((x) => x.t > t + 1e-6) : [...evs].reverse().find((x) => x.t < t - 1e-6);
    if (!e) { toast(`no ${dir > 0 ? "later" : "earlier"} ${kind || "event"}`); return; }
    seek(e.t);
    if (e.robot !== null) select(e.robot);
    const row = { first: e, kind: e.kind, count: 1, robots: new Set(e.robot === null ? [] : [e.robot]), drive: driveOf(e) };
    toast(`${e.t.toFixed(2)} s: ${plainWords(row)}`);
  }
  function playbackKey(e) {
    const k = e.key;
    if (k === " ") { e.preventDefault(); setPlaying(!PB.playing); }
    else if (k === "ArrowRight") { e.preventDefault(); seek(PB.t + 1); }
    else if (k === "ArrowLeft") { e.preventDefault(); seek(PB.t - 1); }
    else if (k === "]") jumpEvent(1);
    else if (k === "[") jumpEvent(-1);
    else if (k === "+" || k === "=") setSpeedSelect(1);
    else if (k === "-" || k === "_") setSpeedSelect(-1);
  }
  function setSpeedSelect(dir) {
    const s = $("pb-speed"), i = Math.max(0, Math.min(s.options.length - 1, s.selectedIndex + dir));
    s.selectedIndex = i; PB.speed = parseFloat(s.value); showPlaybackSpeed();
  }
  function showPlaybackSpeed() { $("speed").textContent = `playback x${fmt(PB.speed)}`; }
  function playbackSerial(i) {
    if (i === null || !PB.perRobotSerial[i]) return [];
    const lines = PB.perRobotSerial[i];
    let k = 0, lo = 0, hi = lines.length - 1;
    while (lo <= hi) { const mid = (lo + hi) >> 1; if (lines[mid][0] <= PB.t + 1e-9) { k = mid + 1; lo = mid + 1; } else hi = mid - 1; }
    return lines.slice(Math.max(0, k - 12), k);
  }
  // The selected robot's eight IR readings over the whole recording: time axis in
  // seconds, the readings on the sensor panel's log scale, a legend by sensor.
  const HIST = { left: 34, right: 6, top: 8, bottom: 22 };
  const SENSOR_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22"];
  function niceStep(span, count) {
    const raw = span / Math.max(1, count), p = 10 ** Math.floor(Math.log10(raw));
    return [1, 2, 5, 10].map((m) => m * p).find((m) => m >= raw) || raw;
  }
  function drawHistoryLines() {
    const cv = $("history"), w = cv.width, h = cv.height, img = document.createElement("canvas");
    img.width = w; img.height = h;
    const c = img.getContext("2d"), times = PB.A.proximity_t, data = PB.A.proximity, n = V.n, i = V.selected;
    const x0 = HIST.left, x1 = w - HIST.right, y0 = HIST.top, y1 = h - HIST.bottom;
    const dur = Math.max(PB.duration, 1e-6);
    const X = (t) => x0 + ((x1 - x0) * t) / dur, Y = (v) => y1 - (y1 - y0) * logY(Math.min(v, IR_MAX));
    c.fillStyle = "rgb(20,22,26)"; c.fillRect(0, 0, w, h);
    c.font = "10px system-ui, sans-serif"; c.textBaseline = "middle"; c.lineWidth = 1;
    c.textAlign = "right";
    for (const v of [0, 10, 100, 1000]) { // the reading axis
      c.strokeStyle = "#3a3f46"; c.beginPath(); c.moveTo(x0, Y(v) + 0.5); c.lineTo(x1, Y(v) + 0.5); c.stroke();
      c.fillStyle = "#999"; c.fillText(String(v), x0 - 4, Y(v));
    }
    c.textAlign = "center";
    const step = niceStep(dur, 5), ticks = [];
    for (let t = 0; t <= dur + 1e-9; t += step) ticks.push(t);
    for (const t of ticks) { // the time axis
      c.strokeStyle = "#777"; c.beginPath(); c.moveTo(X(t) + 0.5, y1); c.lineTo(X(t) + 0.5, y1 + 4); c.stroke();
      c.fillStyle = "#999"; c.fillText(`${+t.toFixed(2)}`, X(t), y1 + 11);
    }
    c.strokeStyle = "#888"; c.beginPath(); c.moveTo(x0 + 0.5, y0); c.lineTo(x0 + 0.5, y1 + 0.5); c.lineTo(x1, y1 + 0.5); c.stroke();
    c.textAlign = "left"; c.fillStyle = "#bbb"; c.fillText("IR reading (log) against time (s)", x0 + 4, y0 + 4);
    if (times && times.length > 1 && i !== null) {
      const stride = Math.max(1, Math.floor(times.length / (2 * w)));
      for (let k = 0; k < 8; k++) {
        c.strokeStyle = SENSOR_COLORS[k]; c.lineWidth = 1.2; c.beginPath();
        for (let j = 0; j < times.length; j += stride) {
          const x = X(times[j]), y = Y(data[(j * n + i) * 8 + k]);
          j ? c.lineTo(x, y) : c.moveTo(x, y);
        }
        c.stroke();
      }
    }
    G.history = { x0, x1, y0, y1, ticks, step };
    const legend = $("history-legend");
    if (!legend.children.length) {
      IR_NAMES.forEach((name, k) => {
        const sp = document.createElement("span"); sp.className = "sensor";
        sp.innerHTML = '<i></i><b></b>'; sp.children[0].style.background = SENSOR_COLORS[k];
        sp.children[1].textContent = name; legend.appendChild(sp);
      });
    }
    PB.historyImg = img;
    drawHistoryCursor();
  }
  function drawHistoryCursor() {
    const cv = $("history"), c = cv.getContext("2d");
    if (!PB.historyImg) return;
    c.drawImage(PB.historyImg, 0, 0);
    const H = G.history, x = H.x0 + ((H.x1 - H.x0) * PB.t) / Math.max(PB.duration, 1e-6);
    c.strokeStyle = "#fff"; c.beginPath(); c.moveTo(x, H.y0); c.lineTo(x, H.y1); c.stroke();
  }
  function drawMarks() {
    const cv = $("marks"), w = cv.clientWidth, h = cv.clientHeight;
    cv.width = w; cv.height = h;
    const c = cv.getContext("2d");
    if (!PB.header) return;
    const dur = Math.max(PB.duration, 1e-6);
    for (const e of PB.header.events) {
      const k = PB.kinds.indexOf(e.kind);
      c.fillStyle = css(robotRGB(k < 0 ? 0 : k));
      c.fillRect(8 + ((w - 16) * e.t) / dur - 1, 0, 2, 7);
    }
  }
  $("pb-play").onclick = () => setPlaying(!PB.playing);
  $("pb-seek").addEventListener("input", (e) => seek(parseFloat(e.target.value)));
  $("pb-speed").onchange = (e) => { PB.speed = parseFloat(e.target.value); showPlaybackSpeed(); };
  $("pb-prev").onclick = () => jumpEvent(-1);
  $("pb-next").onclick = () => jumpEvent(1);

  // ------------------------------------------------------------------ start
  new ResizeObserver(() => { layout(); if (V.mode === "playback") { PB.trailK = -1; playbackTrails(); drawMarks(); } }).observe($("stage"));
  window.khsim = { // for the browser tests and the benchmark
    toPx, toMm, stats, robotRGB,
    toClient: (x, y) => { const r = canvas.getBoundingClientRect(), [px, py] = toPx(x, y); return [r.left + px, r.top + py]; },
    clientToMm: (cx, cy) => { const r = canvas.getBoundingClientRect(); return toMm(cx - r.left, cy - r.top); },
    snapshot: () => ({
      mode: V.mode, editing: V.editing, t: V.t, seq: V.seq, paused: V.paused, speed: V.speed,
      ended: V.ended, n: V.n, poses: Array.from(V.poses), goals: V.goals, selected: V.selected,
      held: Array.from(V.held), connected: V.connected, playing: PB.playing,
      duration: PB.duration, events: V.events.length, objects: Array.from(V.objects || []),
    }),
    pixel: (px, py) => Array.from(ctx.getImageData(Math.round(px * G.dpr), Math.round(py * G.dpr), 1, 1).data),
    redraw: () => { V.dirty = true; return stats.frames; },
    resetStats: () => { stats.frames = 0; stats.states = 0; stats.drawMs = []; stats.latencyMs = []; stats.since = performance.now(); },
    readStats: () => ({ ...stats, seconds: (performance.now() - stats.since) / 1000 }),
    draft: () => E.draft,
    // what the canvas and the panel drew where (canvas pixels, CSS units), for the tests
    drawn: () => ({ legend: G.legendItems || [], legendBox: G.legend ? { ...G.legend, h: G.legendH } : null,
      labels: G.labels || [], scaleBar: G.scaleBar || null, bars: G.bars || [], barsBox: G.barsBox || null,
      barLabels: G.barLabels || [], history: G.history || null,
      table: (() => { const s = world(); if (!s) return null; const [l, t] = toPx(0, s.height), [r, b] = toPx(s.width, 0); return { left: l, top: t, right: r, bottom: b }; })() }),
    rows: () => V.rows.map((r) => ({ t: r.t0, kind: r.kind, text: r.li.children[2].textContent, count: r.count, current: r.li.classList.contains("current"), future: r.li.classList.contains("future") })),
    editBusy: () => E.busy,
    seek,
  };
  connect();
  requestAnimationFrame(loop);
})();
