/* masterhelper replay overlay: draws a run's story on meshcat's viewer.
 *
 * Reads the JSON in <script id="masterhelper-replay"> (written by
 * masterhelper.app.replay_page) and, at every animation instant of meshcat's
 * own animator (viewer.animator), colours each link by its joint's torque use,
 * places the hand-on arrows, the measured wrenches, the virtual-linkage members,
 * the reference ghost and the tool-grasp gaps (meshcat objects below
 * /meshcat/replay/.../story), and fills the overlay: time, per-arm torque bars,
 * unmet torque, legend, toggles and a timeline. `page.html#t=1.25` opens
 * paused at t = 1.25 s (animation time: seconds since the run's first sample).
 */
(function () {
  "use strict";
  var DATA = JSON.parse(document.getElementById("masterhelper-replay").textContent);
  var STYLE = DATA.style, FRAMES = DATA.frames, RUNS = DATA.runs;
  var EPS = 1e-9;
  var state = {measured: false, members: true, ghost: true, magnify: false, last: null,
               dirty: true, playing: true};
  var ui = {};

  // ------------------------------------------------------------------ meshcat
  function ready() {
    return typeof viewer !== "undefined" && viewer.animator &&
      viewer.animator.actions.length > 0;
  }
  function split(path) { return path.split("/").filter(function (x) { return x.length; }); }
  function group(rel) { return viewer.scene_tree.find(["meshcat", "replay"].concat(split(rel))).object; }
  function mesh(path) { return viewer.scene_tree.find(split(path).concat(["<object>"])).object; }
  function now() {
    var a = viewer.animator.actions;
    return a.length ? a[0].time : 0;
  }

  // ------------------------------------------------------------------ data
  function frameAt(t) {
    var lo = 0, hi = FRAMES.length - 1;
    if (t <= FRAMES[0]) return [0, 0];
    if (t >= FRAMES[hi]) return [hi, 0];
    while (hi - lo > 1) {
      var mid = (lo + hi) >> 1;
      if (FRAMES[mid] <= t + EPS) lo = mid; else hi = mid;
    }
    var w = (t - FRAMES[lo]) / (FRAMES[lo + 1] - FRAMES[lo]);
    return [lo, Math.min(Math.max(w, 0), 1)];
  }
  function lerp(series, fw) {
    var a = series[fw[0]], b = series[Math.min(fw[0] + 1, series.length - 1)], w = fw[1];
    return mix(a, b, w);
  }
  function mix(a, b, w) {
    if (a === null || b === null) return null;
    if (typeof a === "number") return a + (b - a) * w;
    var out = [];
    for (var i = 0; i < a.length; i++) out.push(mix(a[i], b[i], w));
    return out;
  }
  function inside(intervals, t) {
    for (var i = 0; i < intervals.length; i++) {
      if (intervals[i][0] - EPS <= t && t < intervals[i][1] - EPS) return true;
    }
    return false;
  }
  function norm(v) { return Math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }
  function colormap(x) {
    var stops = STYLE.colormap.stops, n = stops.length - 1;
    x = Math.min(Math.max(x, 0), 1) * n;
    var k = Math.min(Math.floor(x), n - 1), w = x - k;
    return mix(stops[k], stops[k + 1], w);
  }
  function css(rgb) {
    return "rgb(" + rgb.map(function (c) { return Math.round(255 * c); }).join(",") + ")";
  }

  // ------------------------------------------------------------------ marks
  function aim(obj, point, dir) {  // z axis of obj along unit dir, origin at point
    obj.position.set(point[0], point[1], point[2]);
    var d = dir[2];
    if (d < -1 + 1e-9) { obj.quaternion.set(1, 0, 0, 0); return; }
    // rotation taking z to dir: axis z x dir, angle acos(d); half-angle form
    var x = -dir[1], y = dir[0], s = Math.sqrt(2 * (1 + d));
    obj.quaternion.set(x / s, y / s, 0, s / 2);
  }
  function arrow(rel, point, vec, scale, double) {
    var g = group(rel), length = norm(vec) * scale;
    if (!(norm(vec) > 0) || !(scale > 0)) { g.visible = false; return; }
    var head = DATA.marks.head_length;
    length = Math.max(length, DATA.marks.min_arrow);
    var shaft = Math.max(length - head, 1e-4);
    aim(g, point, vec.map(function (c) { return c / norm(vec); }));
    var s = group(rel + "/shaft");
    s.position.set(0, 0, shaft / 2);
    s.scale.set(1, 1, shaft);
    group(rel + "/head").position.set(0, 0, shaft);
    if (double) group(rel + "/head2").position.set(0, 0, Math.max(shaft - 0.75 * head, 0));
    g.visible = true;
  }
  function segment(rel, a, b) {
    var g = group(rel), d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]], n = norm(d);
    if (!(n > 1e-6)) { g.visible = false; return; }
    aim(g, [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2], d.map(function (c) { return c / n; }));
    g.scale.set(1, 1, n);
    g.visible = true;
    return g;
  }
  function setPose(rel, pose) {
    var g = group(rel);
    g.position.set(pose[0], pose[1], pose[2]);
    var q = pose.slice(3), n = Math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    g.quaternion.set(q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    g.visible = true;
  }
  function onTop(rel, order) {
    ["shaft", "head", "head2"].forEach(function (part) {
      var node = viewer.scene_tree.find(["meshcat", "replay"].concat(split(rel), [part]));
      var obj = node.children["<object>"] ? node.children["<object>"].object : null;
      if (obj && obj.material) { obj.material.depthTest = false; obj.renderOrder = order; }
    });
  }

  // ------------------------------------------------------------------ update
  function marksOnTop() {
    RUNS.forEach(function (run) {
      run.handon.forEach(function (h) { onTop(h.path + "/force", 12); onTop(h.path + "/moment", 11); });
      run.measured.forEach(function (w) { onTop(w.path + "/force", 10); onTop(w.path + "/moment", 10); });
    });
  }
  function update(t) {
    var fw = frameAt(t), M = state.magnify ? STYLE.magnification : 1;
    marksOnTop();
    RUNS.forEach(function (run, r) {
      var stepT = t;
      run.arms.forEach(function (arm, i) {
        var use = arm.use ? lerp(arm.use, fw) : null;
        var sat = arm.sat.map(function (iv) { return inside(iv, stepT); });
        arm.nodes.forEach(function (entry) {
          var coord = entry[1], obj = mesh(entry[0]);
          if (coord === -1 || !obj.material) return;
          var rgb;
          if (coord < 0 || arm.limit === null || arm.limit[coord] === null) rgb = STYLE.neutral;
          else if (sat[coord]) rgb = STYLE.clipped;
          else rgb = colormap(use[coord]);
          obj.material.color.setRGB(rgb[0], rgb[1], rgb[2]);
        });
        bars(r, i, arm, fw, sat);
      });
      run.handon.forEach(function (h) {
        var on = inside(h.on, t), p = lerp(h.point, fw);
        if (!on) { group(h.path + "/force").visible = false; group(h.path + "/moment").visible = false; return; }
        arrow(h.path + "/force", p, lerp(h.force, fw), run.scales.force, false);
        arrow(h.path + "/moment", p, lerp(h.moment, fw), run.scales.moment, true);
      });
      run.measured.forEach(function (w) {
        if (!state.measured) { group(w.path + "/force").visible = false; group(w.path + "/moment").visible = false; return; }
        var p = lerp(w.point, fw);
        arrow(w.path + "/force", p, lerp(w.force, fw), run.scales.measured_force, false);
        arrow(w.path + "/moment", p, lerp(w.moment, fw), run.scales.measured_moment, true);
      });
      var grasps = lerp(run.grasp_points, fw);
      run.members.forEach(function (m) {
        if (!state.members) { group(m.path).visible = false; return; }
        var g = segment(m.path, grasps[m.a], grasps[m.b]);
        if (!g) return;
        var T = lerp(m.tension, fw), w = Math.min(Math.abs(T) / run.scales.tension, 1);
        var full = T >= 0 ? STYLE.tension : STYLE.compression;
        var rgb = mix([0.85, 0.85, 0.87], full, w);
        var obj = mesh("/meshcat/replay/" + m.path);
        if (obj.material) obj.material.color.setRGB(rgb[0], rgb[1], rgb[2]);
      });
      var gaps = lerp(run.gaps, fw), worst = 0;
      gaps.forEach(function (gap, i) {
        worst = Math.max(worst, norm(gap));
        var a = grasps[i], b = [a[0] + M * gap[0], a[1] + M * gap[1], a[2] + M * gap[2]];
        segment(run.gap_path + "_" + i, a, b);
      });
      if (run.ghost) {
        if (state.ghost) setPose(run.ghost.path, lerp(M > 1 ? run.ghost.magnified : run.ghost.pose, fw));
        else group(run.ghost.path).visible = false;
      }
      var info = ui.runs[r];
      info.unmet.textContent = fmt(lerp(run.unmet, fw), 3) + " N m";
      info.gap.textContent = fmt(1e3 * worst, 3) + " mm";
      info.error.textContent = run.ghost ? fmt(1e3 * lerp(run.ghost.position_error, fw), 3) + " mm" : "n/a";
    });
    ui.time.textContent = "t = " + (t + DATA.t0).toFixed(3) + " s";
    ui.scrub.value = t;
    ui.play.textContent = viewer.animator.playing ? "pause" : "play";
    ui.mag.textContent = state.magnify ? "error \u00d7" + STYLE.magnification + " (ghost and gaps)" : "";
    viewer.set_dirty();
  }
  function fmt(x, digits) {
    if (x === null || x === undefined) return "n/a";
    if (x !== 0 && Math.abs(x) < 1e-3) return x.toExponential(2);
    return x.toFixed(digits);
  }
  function bars(r, i, arm, fw, sat) {
    var cells = ui.runs[r].bars[i];
    var values = arm.use ? lerp(arm.use, fw) : null, abs = lerp(arm.abs, fw);
    var need = arm.need ? lerp(arm.need, fw) : null;
    cells.forEach(function (cell, j) {
      var limited = arm.limit !== null && arm.limit[j] !== null;
      var v = limited ? values[j] : abs[j];
      cell.fill.style.height = (100 * Math.min(v, 1) / 1.25) + "%";
      cell.fill.style.background = css(!limited ? STYLE.neutral : sat[j] ? STYLE.clipped : colormap(v));
      if (limited && need !== null && need[j] !== null) {
        cell.need.style.display = "block";
        cell.need.style.bottom = (100 * Math.min(need[j], 1.25) / 1.25) + "%";
      } else cell.need.style.display = "none";
    });
  }

  // ------------------------------------------------------------------ overlay
  function el(tag, css, text, parent) {
    var e = document.createElement(tag);
    if (css) e.style.cssText = css;
    if (text !== undefined) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }
  function build() {
    var font = "font:11px 'DejaVu Sans',sans-serif;color:#222;";
    var panel = "position:fixed;z-index:5;background:rgba(255,255,255,0.86);border:1px solid #ccc;padding:6px 8px;" + font;
    var info = el("div", panel + "left:6px;top:6px;max-width:330px;", undefined, document.body);
    info.id = "mh-info";
    ui.time = el("div", "font-weight:bold;font-size:14px;", "", info);
    ui.mag = el("div", "color:#b00;font-weight:bold;", "", info);
    ui.runs = RUNS.map(function (run) {
      var box = el("div", "margin-top:4px;", undefined, info);
      el("div", "font-weight:bold;", run.name + " \u2014 " + run.allocator + ", plant " + run.plant, box);
      var line = el("div", "", "unmet torque ", box);
      var unmet = el("span", "", "", line);
      el("span", "", "; object error ", line);
      var error = el("span", "", "", line);
      el("span", "", "; weld gap ", line);
      var gap = el("span", "", "", line);
      run.notes.forEach(function (n) { el("div", "color:#a60;", n, box); });
      return {unmet: unmet, gap: gap, error: error, bars: []};
    });
    legend(info);
    toggles(info);
    barsPanel();
    timeline();
  }
  function legend(parent) {
    var box = el("div", "margin-top:6px;border-top:1px solid #ddd;padding-top:4px;", undefined, parent);
    var stops = STYLE.colormap.stops.map(css).join(",");
    var row = el("div", "display:flex;align-items:center;gap:4px;", undefined, box);
    el("span", "", "0", row);
    el("span", "display:inline-block;width:110px;height:10px;background:linear-gradient(to right," + stops + ");", undefined, row);
    el("span", "", "1  torque use |\u03c4|/limit (" + STYLE.colormap.name + ")", row);
    var row2 = el("div", "display:flex;align-items:center;gap:4px;", undefined, box);
    el("span", "display:inline-block;width:12px;height:10px;background:" + css(STYLE.clipped), undefined, row2);
    el("span", "", "clipped at its limit", row2);
    el("span", "display:inline-block;width:12px;height:10px;margin-left:8px;background:" + css(STYLE.neutral), undefined, row2);
    el("span", "", "no limit", row2);
    var s = RUNS[0].scales;
    function key(color, text) {
      var r = el("div", "display:flex;align-items:center;gap:4px;", undefined, box);
      el("span", "display:inline-block;width:18px;height:4px;background:" + css(color), undefined, r);
      el("span", "", text, r);
    }
    key(STYLE.handon_force, "hand-on force: " + per(s.force, "N"));
    key(STYLE.handon_moment, "hand-on moment (\u21c9 double head): " + per(s.moment, "N m"));
    key(STYLE.measured, "plant's constraint wrench: " + per(s.measured_force, "N") + ", " + per(s.measured_moment, "N m"));
    key(STYLE.tension, "member tension (compression amber), full at " + s.tension.toPrecision(3) + " N");
    key(STYLE.ghost, "reference object (wireframe ghost), tool-grasp gaps");
    el("div", "color:#666;", "arrows shorter than " + (100 * DATA.marks.min_arrow).toFixed(0) + " cm are drawn at that length", box);
  }
  function per(scale, unit) {
    if (!(scale > 0)) return "none in this run";
    var cm = 100 * scale;
    var text = scale >= 1 ? String(+scale.toPrecision(2)) + " m" :
      cm >= 1 ? String(+cm.toPrecision(2)) + " cm" : String(+(1000 * scale).toPrecision(2)) + " mm";
    return text + " per " + unit;
  }
  function toggles(parent) {
    var box = el("div", "margin-top:4px;", undefined, parent);
    [["members", "members"], ["ghost", "ghost"], ["measured", "constraint wrench"],
     ["magnify", "error \u00d7" + STYLE.magnification]].forEach(function (pair) {
      var label = el("label", "margin-right:8px;white-space:nowrap;", undefined, box);
      var box_ = el("input", "", undefined, label);
      box_.type = "checkbox";
      box_.checked = state[pair[0]];
      box_.addEventListener("change", function () { state[pair[0]] = box_.checked; state.dirty = true; });
      el("span", "", " " + pair[1], label);
    });
  }
  function barsPanel() {
    var panel = el("div", "position:fixed;z-index:5;right:6px;bottom:44px;background:rgba(255,255,255,0.86);border:1px solid #ccc;padding:4px 6px;font:11px 'DejaVu Sans',sans-serif;color:#222;display:flex;gap:10px;", undefined, document.body);
    panel.id = "mh-bars";
    RUNS.forEach(function (run, r) {
      run.arms.forEach(function (arm, i) {
        var box = el("div", "", undefined, panel);
        el("div", "text-align:center;", (RUNS.length > 1 ? run.allocator + ": " : "") + arm.name + " (" + arm.role + ")", box);
        var row = el("div", "display:flex;gap:2px;justify-content:center;", undefined, box);
        var cells = arm.labels.map(function (label, j) {
          var cell = el("div", "position:relative;width:10px;height:56px;background:#eee;border:1px solid #bbb;", undefined, row);
          cell.title = label + (arm.limit && arm.limit[j] !== null ? " (limit " + arm.limit[j] + " N m)" : " (no limit)");
          var fill = el("div", "position:absolute;left:0;right:0;bottom:0;height:0;", undefined, cell);
          if (arm.limit && arm.limit[j] !== null) {
            el("div", "position:absolute;left:-2px;right:-2px;bottom:80%;height:0;border-top:2px solid #000;", undefined, cell);
          }
          var need = el("div", "position:absolute;left:0;right:0;height:0;border-top:2px dotted #b00;display:none;", undefined, cell);
          return {fill: fill, need: need};
        });
        ui.runs[r].bars[i] = cells;
      });
    });
    el("div", "align-self:flex-end;color:#555;max-width:90px;", "bars: torque use per joint; black line: the limit; dotted: required", panel);
  }
  function timeline() {
    var bar = el("div", "position:fixed;z-index:5;left:0;right:0;bottom:0;height:36px;background:rgba(255,255,255,0.9);border-top:1px solid #ccc;display:flex;align-items:center;gap:8px;padding:0 8px;font:12px 'DejaVu Sans',sans-serif;", undefined, document.body);
    bar.id = "mh-timeline";
    ui.play = el("button", "width:56px;", "pause", bar);
    ui.play.addEventListener("click", function () {
      if (viewer.animator.playing) viewer.animator.pause(); else viewer.animator.play();
      state.dirty = true;
    });
    var track = el("div", "position:relative;flex:1;height:24px;", undefined, bar);
    var marks = el("div", "position:absolute;left:0;right:0;top:0;height:5px;", undefined, track);
    var duration = DATA.duration > 0 ? DATA.duration : 1;
    RUNS.forEach(function (run) {  // clipped spans of every joint, on the timeline
      run.arms.forEach(function (arm) {
        arm.sat.forEach(function (iv) {
          iv.forEach(function (span) {
            el("div", "position:absolute;top:0;height:5px;background:" + css(STYLE.clipped) + ";left:" + (100 * span[0] / duration) + "%;width:" + Math.max(100 * (span[1] - span[0]) / duration, 0.2) + "%;", undefined, marks);
          });
        });
      });
    });
    ui.scrub = el("input", "position:absolute;left:0;right:0;top:6px;width:100%;margin:0;", undefined, track);
    ui.scrub.type = "range";
    ui.scrub.min = 0;
    ui.scrub.max = DATA.duration;
    ui.scrub.step = "any";
    ui.scrub.addEventListener("input", function () { seek(parseFloat(ui.scrub.value)); });
    el("span", "white-space:nowrap;color:#555;", "red: clipped; drag to scrub; link: #t=SECONDS", bar);
  }

  // ------------------------------------------------------------------ time
  function seek(t) {
    viewer.animator.pause();
    viewer.animator.seek(t);
    update(now());
    state.last = now();
  }
  function fromHash() {
    var text = new URLSearchParams(location.hash.slice(1)).get("t");
    if (text === null) return false;
    var t = parseFloat(text);
    if (!isFinite(t)) return false;
    seek(Math.min(Math.max(t, 0), DATA.duration));
    return true;
  }
  function tick() {
    var t = now();
    if (state.dirty || t !== state.last) {
      // A transform that arrived after a seek would stand until the next one: re-seek.
      if (state.dirty && !viewer.animator.playing) { viewer.animator.seek(t); t = now(); }
      state.dirty = false;
      state.last = t;
      update(t);
    }
    requestAnimationFrame(tick);
  }
  function watchCommands() {
    // meshcat's static page feeds its commands through fetch() promises (the live page
    // through its websocket), in no fixed order: a mesh or a property that arrives
    // after the overlay drew an instant would undo it, so every command redraws.
    if (typeof viewer === "undefined" || viewer.__masterhelperWatched) return;
    var handle = viewer.handle_command.bind(viewer);
    viewer.handle_command = function (cmd) { handle(cmd); state.dirty = true; };
    viewer.__masterhelperWatched = true;
  }
  watchCommands();
  function start() {
    watchCommands();
    if (!ready()) { setTimeout(start, 20); return; }
    build();
    if (!fromHash()) update(now());
    window.addEventListener("hashchange", fromHash);
    document.body.dataset.replayReady = "1";
    requestAnimationFrame(tick);
  }
  start();
})();
