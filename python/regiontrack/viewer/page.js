(function () {
  "use strict";
  var meta = JSON.parse(document.getElementById("rt-meta").textContent);
  function bytes(id) {
    var text = document.getElementById("rt-" + id).textContent.trim();
    var bin = atob(text), out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out.buffer;
  }
  function f32(id) { return new Float32Array(bytes(id)); }
  function has(id) { return document.getElementById("rt-" + id) !== null; }

  var n = meta.dim, F = meta.n_frames, M = meta.n_drawn;
  var T = f32("t"), X = f32("x"), AINV = f32("A_inv"), XO = f32("x_o"), OUT = f32("outline");
  var AGENTS = new Int32Array(bytes("agents"));
  var HOVER = meta.hover.map(function (h) { return { key: h[0], label: h[1], unit: h[2], data: f32(h[0]) }; });
  var SERIES = meta.series.map(function (s) {
    return { key: s[0], label: s[1], unit: s[2], t: f32("series_" + s[0] + "_t"), v: f32("series_" + s[0]) };
  });
  var P = OUT.length / n;  // outline points (NaN rows separate the curves)
  var OBST = has("obstacles") ? f32("obstacles") : new Float32Array(0);  // world frame, NaN-separated

  var REGION = "#1f4e9c", ROBOT = "#c62828", TRAIL = "rgba(46,125,50,0.55)";
  var OBSTACLE = "#555", OBSTACLE_FILL = "rgba(120,120,120,0.45)";
  var main = document.getElementById("main"), ctx = main.getContext("2d");
  var slider = document.getElementById("slider"), timeLabel = document.getElementById("time");
  var playButton = document.getElementById("play"), speedSelect = document.getElementById("speed");
  var trailBox = document.getElementById("trail"), viewSelect = document.getElementById("view");
  var tip = document.getElementById("tip");
  slider.max = String(F - 1);
  if (n === 3) document.getElementById("viewbox").hidden = false;

  var state = { frame: 0, playing: false, simTime: T[0], lastWall: 0, drawn: 0, hovered: -1,
                az: -1.15, el: 0.42, zoom: 1, view: n === 3 ? "3d" : "2d" };
  var followBox = document.getElementById("follow");
  if (n === 3) document.getElementById("dragnote").hidden = false;
  var screenX = new Float32Array(M), screenY = new Float32Array(M);

  // --- canvas sizing (sharp on high-DPI screens) ---
  function sizeCanvas(c, w, h) {
    var r = window.devicePixelRatio || 1;
    c.width = Math.round(w * r); c.height = Math.round(h * r);
    c.style.width = w + "px"; c.style.height = h + "px";
    c.getContext("2d").setTransform(r, 0, 0, r, 0, 0);
  }
  // The canvas takes the run's proportions (2-D and x-y), within limits.
  var W = 760, H = 520;
  if (n === 2) H = Math.round(Math.max(340, Math.min(620, 36 + (W - 36) * (meta.hi[1] - meta.lo[1]) /
                                                                   Math.max(meta.hi[0] - meta.lo[0], 1e-9))));
  sizeCanvas(main, W, H);

  // --- projection: world point -> screen, fixed for 2-D and x-y, following the rotation in 3-D ---
  var lo = meta.lo, hi = meta.hi, center = [], proj = { s: 1, ox: 0, oy: 0, cx: 0, cy: 0 };
  for (var c = 0; c < n; c++) center.push(0.5 * (lo[c] + hi[c]));
  function rotated(px, py, pz) {
    // Turn by az about z, then tilt by el: screen right = (cos az, sin az, 0), up mixes z and depth.
    var a = Math.cos(state.az) * px + Math.sin(state.az) * py;
    var b = -Math.sin(state.az) * px + Math.cos(state.az) * py;
    return [a, Math.cos(state.el) * pz + Math.sin(state.el) * b];
  }
  function planar(p) {  // p: [x, y(, z)] relative to the centre -> [right, up]
    return state.view === "3d" ? rotated(p[0], p[1], p[2]) : [p[0], p[1]];
  }
  function fit() {
    // The view's centre: the middle of everything, or x_o(t) when following the region.
    var xs = [], ys = [], follow = followBox.checked, k0 = state.frame;
    for (var c = 0; c < n; c++) center[c] = follow ? XO[k0 * n + c] : 0.5 * (lo[c] + hi[c]);
    var corners = n === 3 ? 8 : 4;
    for (var k = 0; k < corners; k++) {
      var p = [];
      for (var c2 = 0; c2 < n; c2++) {
        var half = follow ? meta.follow[c2] : 0.5 * (hi[c2] - lo[c2]);
        p.push((k >> c2) & 1 ? half : -half);
      }
      var q = planar(p); xs.push(q[0]); ys.push(q[1]);
    }
    var x0 = Math.min.apply(null, xs), x1 = Math.max.apply(null, xs);
    var y0 = Math.min.apply(null, ys), y1 = Math.max.apply(null, ys);
    var pad = 18;
    proj.s = state.zoom * Math.min((W - 2 * pad) / Math.max(x1 - x0, 1e-9), (H - 2 * pad) / Math.max(y1 - y0, 1e-9));
    proj.ox = W / 2 - proj.s * 0.5 * (x0 + x1); proj.oy = H / 2 + proj.s * 0.5 * (y0 + y1);
  }
  function toScreen(p, out) {
    var q = planar(p);
    out[0] = proj.ox + proj.s * q[0]; out[1] = proj.oy - proj.s * q[1];
  }

  // --- height colour for the x-y view of a 3-D run ---
  var RAMP = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  function heightColor(z) {
    var u = Math.max(0, Math.min(1, (z - lo[2]) / Math.max(hi[2] - lo[2], 1e-12))) * (RAMP.length - 1);
    var i = Math.min(RAMP.length - 2, Math.floor(u)), f = u - i, a = RAMP[i], b = RAMP[i + 1];
    return "rgb(" + Math.round(a[0] + f * (b[0] - a[0])) + "," + Math.round(a[1] + f * (b[1] - a[1])) + "," +
      Math.round(a[2] + f * (b[2] - a[2])) + ")";
  }

  function fmt(v) {
    if (!isFinite(v)) return String(v);
    var a = Math.abs(v);
    return (a !== 0 && (a < 1e-3 || a >= 1e5)) ? v.toExponential(3) : v.toPrecision(4);
  }
  function fmtTime(t) { return "t = " + t.toFixed(2) + " s"; }
  function short(v) { return String(+v.toPrecision(4)); }  // no trailing zeros

  var tmp = [0, 0], pt = [0, 0, 0];
  function agentPoint(k, j) {
    var base = (k * M + j) * n;
    for (var c = 0; c < n; c++) pt[c] = X[base + c] - center[c];
    return pt;
  }

  function drawOutline(k) {
    var A = AINV.subarray(k * n * n, (k + 1) * n * n), xo = XO.subarray(k * n, (k + 1) * n);
    ctx.strokeStyle = REGION;
    ctx.lineWidth = n === 3 ? 0.8 : 1.6;  // a 3-D wireframe stays light
    ctx.globalAlpha = n === 3 ? 0.55 : 1.0;
    ctx.beginPath();
    var pen = false, w = [0, 0, 0];
    for (var p = 0; p < P; p++) {
      var Tp = OUT.subarray(p * n, (p + 1) * n);
      if (isNaN(Tp[0])) { pen = false; continue; }
      for (var r = 0; r < n; r++) {  // x = x_o + A^-1 T
        var s = xo[r];
        for (var c = 0; c < n; c++) s += A[r * n + c] * Tp[c];
        w[r] = s - center[r];
      }
      toScreen(w, tmp);
      if (pen) ctx.lineTo(tmp[0], tmp[1]); else ctx.moveTo(tmp[0], tmp[1]);
      pen = true;
    }
    ctx.stroke();
    ctx.globalAlpha = 1.0;
  }

  function drawObstacles() {
    if (!OBST.length) return;
    ctx.strokeStyle = OBSTACLE; ctx.fillStyle = OBSTACLE_FILL;
    ctx.lineWidth = n === 3 ? 0.7 : 1.2;
    ctx.beginPath();
    var pen = false, w = [0, 0, 0];
    for (var p = 0; p < OBST.length / n; p++) {
      if (isNaN(OBST[p * n])) { pen = false; continue; }
      for (var r = 0; r < n; r++) w[r] = OBST[p * n + r] - center[r];
      toScreen(w, tmp);
      if (pen) ctx.lineTo(tmp[0], tmp[1]); else ctx.moveTo(tmp[0], tmp[1]);
      pen = true;
    }
    if (n === 2) ctx.fill();
    ctx.stroke();
  }

  function drawTrails(k) {
    var t0 = T[k] - 3.0, k0 = k;
    while (k0 > 0 && T[k0 - 1] >= t0) k0--;
    // At most ~40 points per trail, and ~200k segments in all.
    var stride = Math.max(1, Math.ceil((k - k0) / 40), Math.ceil((k - k0) * M / 200000));
    ctx.strokeStyle = TRAIL; ctx.lineWidth = 1.0;
    ctx.beginPath();
    for (var j = 0; j < M; j++) {
      var first = true;
      for (var q = k0; ; q += stride) {
        if (q > k) q = k;
        toScreen(agentPoint(q, j), tmp);
        if (first) ctx.moveTo(tmp[0], tmp[1]); else ctx.lineTo(tmp[0], tmp[1]);
        first = false;
        if (q === k) break;
      }
    }
    ctx.stroke();
  }

  function drawRobots(k) {
    var radius = M > 2000 ? 1.6 : M > 300 ? 2.4 : 3.4, drawn = 0, xy = n === 3 && state.view === "xy";
    var order = [];
    for (var j = 0; j < M; j++) {
      var p = agentPoint(k, j);
      toScreen(p, tmp);
      screenX[j] = tmp[0]; screenY[j] = tmp[1];
      if (isFinite(tmp[0]) && isFinite(tmp[1])) order.push(j);
    }
    if (xy) order.sort(function (a, b) { return X[(k * M + a) * n + 2] - X[(k * M + b) * n + 2]; });
    ctx.lineWidth = 0.5; ctx.strokeStyle = "#fff";
    for (var i = 0; i < order.length; i++) {
      var j2 = order[i];
      ctx.fillStyle = xy ? heightColor(X[(k * M + j2) * n + 2]) : ROBOT;
      if (M > 5000) { ctx.fillRect(screenX[j2] - radius, screenY[j2] - radius, 2 * radius, 2 * radius); }
      else {
        ctx.beginPath(); ctx.arc(screenX[j2], screenY[j2], radius, 0, 2 * Math.PI); ctx.fill();
        if (M <= 2000) ctx.stroke();
      }
      drawn++;
    }
    if (state.hovered >= 0) {
      ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.arc(screenX[state.hovered], screenY[state.hovered], radius + 3, 0, 2 * Math.PI);
      ctx.stroke();
    }
    return drawn;
  }

  function drawAxes() {
    ctx.fillStyle = "#666"; ctx.font = "12px Georgia, serif";
    if (state.view === "3d") {
      // An axis cross at the lower left: x, y, z directions under the current rotation.
      var names = ["x", "y", "z"], colors = ["#a33", "#3a3", "#33a"], ox = 40, oy = H - 40;
      for (var c = 0; c < 3; c++) {
        var e = [0, 0, 0]; e[c] = 1;
        var q = rotated(e[0], e[1], e[2]);
        ctx.strokeStyle = colors[c]; ctx.lineWidth = 1.5; ctx.beginPath();
        ctx.moveTo(ox, oy); ctx.lineTo(ox + 24 * q[0], oy - 24 * q[1]); ctx.stroke();
        ctx.fillStyle = colors[c]; ctx.fillText(names[c], ox + 30 * q[0] - 3, oy - 30 * q[1] + 4);
      }
      return;
    }
    // A scale bar: a round length near a fifth of the width.
    var target = (W / 5) / proj.s, pow = Math.pow(10, Math.floor(Math.log(target) / Math.LN10));
    var len = [1, 2, 5, 10].map(function (m) { return m * pow; })
      .filter(function (L) { return L <= target; }).pop() || pow;
    ctx.strokeStyle = "#444"; ctx.lineWidth = 1.5; ctx.beginPath();
    ctx.moveTo(20, H - 20); ctx.lineTo(20 + len * proj.s, H - 20); ctx.stroke();
    ctx.fillStyle = "#444"; ctx.fillText(short(len) + " m", 24, H - 26);
    if (n === 3) {  // the height colour scale, beside the scale bar
      var x0 = 60 + W / 5;
      for (var i = 0; i < 120; i++) {
        ctx.fillStyle = heightColor(lo[2] + (hi[2] - lo[2]) * i / 119);
        ctx.fillRect(x0 + i, H - 26, 1.5, 10);
      }
      ctx.fillStyle = "#444";
      ctx.fillText("z: " + short(lo[2]) + " m", x0, H - 32);
      ctx.fillText(short(hi[2]) + " m", x0 + 120 - ctx.measureText(short(hi[2]) + " m").width, H - 32);
    }
  }

  function draw() {
    var k = state.frame;
    if (followBox.checked) fit();
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    drawObstacles();
    if (trailBox.checked) drawTrails(k);
    drawOutline(k);
    state.drawn = drawRobots(k);
    drawAxes();
    ctx.fillStyle = "#222"; ctx.font = "15px Georgia, serif";
    ctx.fillText(fmtTime(T[k]), W - 130, 24);
    timeLabel.textContent = fmtTime(T[k]);
    slider.value = String(k);
    plots.forEach(drawPlot);
    if (state.hovered >= 0) showTip();
  }

  // --- linked plots: log scale, knots dotted, a cursor at t ---
  var plots = SERIES.map(function (s) {
    var c = document.createElement("canvas");
    document.getElementById("side").appendChild(c);
    sizeCanvas(c, 330, 150);
    var positive = Array.prototype.filter.call(s.v, function (v) { return v > 0 && isFinite(v); });
    var top = positive.length ? Math.max.apply(null, positive) : 1;
    var bottom = positive.length ? Math.min.apply(null, positive) : 0.1;
    bottom = Math.max(bottom, top * 1e-9);
    var y1 = Math.ceil(Math.log(top) / Math.LN10 + 1e-9), y0 = Math.floor(Math.log(bottom) / Math.LN10);
    if (y1 <= y0) y1 = y0 + 1;
    var item = { s: s, canvas: c, ctx: c.getContext("2d"), y0: y0, y1: y1, floor: bottom };
    function seek(ev) {
      var r = c.getBoundingClientRect(), u = (ev.clientX - r.left - item.left) / item.width;
      setTime(T[0] + Math.max(0, Math.min(1, u)) * (T[F - 1] - T[0]));
    }
    c.addEventListener("mousedown", function (ev) { item.dragging = true; seek(ev); });
    c.addEventListener("mousemove", function (ev) { if (item.dragging) seek(ev); });
    window.addEventListener("mouseup", function () { item.dragging = false; });
    return item;
  });
  var t0 = T[0], t1 = T[F - 1] > T[0] ? T[F - 1] : T[0] + 1;
  function drawPlot(item) {
    var g = item.ctx, s = item.s, w = 330, h = 150;
    var L = 46, R = 8, TOP = 20, B = 22, pw = w - L - R, ph = h - TOP - B;
    item.left = L; item.width = pw;
    function X_(t) { return L + pw * (t - t0) / (t1 - t0); }
    function Y_(v) {  // data below the axis' bottom sit on it
      var e = Math.max(Math.log(Math.max(v, 1e-300)) / Math.LN10, item.y0);
      return TOP + ph * (item.y1 - e) / (item.y1 - item.y0);
    }
    g.clearRect(0, 0, w, h); g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
    g.font = "11px Georgia, serif"; g.fillStyle = "#333"; g.strokeStyle = "#ddd"; g.lineWidth = 1;
    var step = Math.max(1, Math.ceil((item.y1 - item.y0) / 4));
    for (var e = item.y0; e <= item.y1; e += step) {
      var y = Y_(Math.pow(10, e));
      g.beginPath(); g.moveTo(L, y); g.lineTo(L + pw, y); g.stroke();
      g.fillText("1e" + e, 6, y + 4);
    }
    var tickStep = Math.pow(10, Math.floor(Math.log((t1 - t0) / 2) / Math.LN10));
    if ((t1 - t0) / tickStep > 8) tickStep *= 2;
    if ((t1 - t0) / tickStep > 8) tickStep *= 2.5;
    g.textAlign = "center";
    for (var tt = Math.ceil(t0 / tickStep) * tickStep; tt <= t1 + 1e-9; tt += tickStep) {
      var label = String(+tt.toPrecision(6)) + (tt + tickStep > t1 + 1e-9 ? " s" : "");
      g.fillText(label, Math.min(X_(tt), w - g.measureText(label).width / 2 - 1), h - 7);
    }
    g.textAlign = "left";
    g.strokeStyle = "#999"; g.setLineDash([2, 3]);
    meta.knots.forEach(function (kt) { g.beginPath(); g.moveTo(X_(kt), TOP); g.lineTo(X_(kt), TOP + ph); g.stroke(); });
    g.setLineDash([]);
    g.strokeStyle = "#bbb"; g.strokeRect(L, TOP, pw, ph);
    g.strokeStyle = "#111"; g.lineWidth = 1.1; g.beginPath();
    for (var i = 0; i < s.t.length; i++) {
      var px = X_(s.t[i]), py = Y_(s.v[i]);
      if (i === 0) g.moveTo(px, py); else g.lineTo(px, py);
    }
    g.stroke();
    // cursor at t, and the value there (the last sample at or before t)
    var t = T[state.frame], lo_ = 0, hi_ = s.t.length - 1;
    while (lo_ < hi_) { var mid = (lo_ + hi_ + 1) >> 1; if (s.t[mid] <= t) lo_ = mid; else hi_ = mid - 1; }
    g.strokeStyle = ROBOT; g.lineWidth = 1.2;
    g.beginPath(); g.moveTo(X_(t), TOP); g.lineTo(X_(t), TOP + ph); g.stroke();
    g.fillStyle = "#222"; g.font = "12px Georgia, serif";
    g.fillText(s.label + " = " + fmt(s.v[lo_]) + (s.unit ? " " + s.unit : ""), L, 14);
  }

  // --- hover ---
  var mouse = { x: 0, y: 0 };
  function nearest(mx, my) {
    var best = -1, bestD = 100;  // within 10 px
    for (var j = 0; j < M; j++) {
      var dx = screenX[j] - mx, dy = screenY[j] - my, d = dx * dx + dy * dy;
      if (d < bestD) { bestD = d; best = j; }
    }
    return best;
  }
  function tipText(j) {
    var k = state.frame, lines = ["robot " + AGENTS[j] + "   (" + fmtTime(T[k]) + ")"];
    HOVER.forEach(function (h) { lines.push(h.label + " = " + fmt(h.data[k * M + j]) + " " + h.unit); });
    return lines.join("\n");
  }
  function showTip() {
    tip.textContent = tipText(state.hovered);
    tip.style.display = "block";
    tip.style.left = (mouse.cx + 14) + "px"; tip.style.top = (mouse.cy + 14) + "px";
  }
  var drag = null;
  main.addEventListener("mousemove", function (ev) {
    var r = main.getBoundingClientRect();
    mouse.x = ev.clientX - r.left; mouse.y = ev.clientY - r.top; mouse.cx = ev.clientX; mouse.cy = ev.clientY;
    if (drag && state.view === "3d") {
      state.az = drag.az - (ev.clientX - drag.x) * 0.01;
      state.el = Math.max(-1.5, Math.min(1.5, drag.el + (ev.clientY - drag.y) * 0.01));
      fit(); draw(); return;
    }
    var j = nearest(mouse.x, mouse.y);
    if (j !== state.hovered) { state.hovered = j; draw(); }
    if (j < 0) tip.style.display = "none"; else showTip();
  });
  main.addEventListener("mouseleave", function () { state.hovered = -1; tip.style.display = "none"; draw(); });
  main.addEventListener("mousedown", function (ev) {
    drag = { x: ev.clientX, y: ev.clientY, az: state.az, el: state.el };
  });
  window.addEventListener("mouseup", function () { drag = null; });

  // --- time ---
  function setFrame(k) {
    k = Math.max(0, Math.min(F - 1, Math.round(k)));
    state.frame = k; state.simTime = T[k];
    draw();
  }
  function frameAt(t) {  // the last frame at or before t
    var a = 0, b = F - 1;
    while (a < b) { var m = (a + b + 1) >> 1; if (T[m] <= t) a = m; else b = m - 1; }
    return a;
  }
  function setTime(t) { setFrame(frameAt(t)); }
  function tick(wall) {
    if (!state.playing) return;
    var dt = state.lastWall ? (wall - state.lastWall) / 1000 : 0;
    state.lastWall = wall;
    state.simTime += dt * parseFloat(speedSelect.value);
    if (state.simTime >= T[F - 1]) { state.simTime = T[F - 1]; pause(); }
    state.frame = frameAt(state.simTime);
    draw();
    if (state.playing) requestAnimationFrame(tick);
  }
  function play() {
    if (state.frame >= F - 1) { state.frame = 0; state.simTime = T[0]; }
    state.playing = true; state.lastWall = 0; playButton.innerHTML = "&#10074;&#10074; pause";
    requestAnimationFrame(tick);
  }
  function pause() { state.playing = false; playButton.innerHTML = "&#9654; play"; }
  playButton.addEventListener("click", function () { if (state.playing) pause(); else play(); });
  slider.addEventListener("input", function () { pause(); setFrame(parseInt(slider.value, 10)); });
  trailBox.addEventListener("change", draw);
  followBox.addEventListener("change", function () { fit(); draw(); });
  document.getElementById("reset").addEventListener("click", function () {
    state.zoom = 1; state.az = -1.15; state.el = 0.42; fit(); draw();
  });
  main.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    state.zoom = Math.max(0.2, Math.min(200, state.zoom * Math.exp(-0.0015 * ev.deltaY)));
    fit(); draw();
  }, { passive: false });
  viewSelect.addEventListener("change", function () { state.view = viewSelect.value; fit(); draw(); });
  document.addEventListener("keydown", function (ev) {
    if (ev.key === " ") { ev.preventDefault(); if (state.playing) pause(); else play(); }
    else if (ev.key === "ArrowRight") { pause(); setFrame(state.frame + 1); }
    else if (ev.key === "ArrowLeft") { pause(); setFrame(state.frame - 1); }
  });

  // A small API for scripts and tests.
  window.regiontrackViewer = {
    setFrame: setFrame, setTime: setTime, play: play, pause: pause,
    setView: function (v) { if (n === 3) { state.view = v; viewSelect.value = v; fit(); draw(); } },
    state: function () {
      return { frame: state.frame, time: T[state.frame], drawnRobots: state.drawn, frames: F, robots: M,
               playing: state.playing, view: state.view, zoom: state.zoom, follow: followBox.checked,
               hovered: state.hovered >= 0 ? AGENTS[state.hovered] : null,
               tip: tip.style.display === "block" ? tip.textContent : "" };
    },
    screenPosition: function (j) {  // client coordinates of drawn robot j (0-based among the drawn)
      var r = main.getBoundingClientRect();
      return { x: r.left + screenX[j], y: r.top + screenY[j] };
    }
  };
  fit();
  setFrame(0);
  document.body.setAttribute("data-ready", "1");
})();
