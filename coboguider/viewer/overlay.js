// CoboGuider's panel over the meshcat view: camera, HUD (level, reason, numbers), legend and,
// on a recording's page, a timeline with a cursor that follows playback and seeks on click.
// Settings come from the JSON in #coboguider-settings (written by coboguider/viewer/page.py).
(function () {
  "use strict";
  const S = JSON.parse(document.getElementById("coboguider-settings").textContent);
  const pane = document.getElementById("meshcat-pane");
  const timeline = S.timeline;
  const $ = (id) => document.getElementById(id);

  // ------------------------------------------------------------------ 3D pane size and camera
  if (timeline) {
    document.body.classList.add("cg-with-timeline");
  }
  const setSize = viewer.set_3d_pane_size.bind(viewer);
  viewer.set_3d_pane_size = (w, h) => setSize(w === undefined ? pane.offsetWidth : w,
                                               h === undefined ? pane.offsetHeight : h);
  viewer.set_3d_pane_size();

  function placeCamera() {
    // meshcat turns its scene by -90 deg about x (z up) and keeps its camera under
    // /Cameras/default/rotated, which turns it back: the camera and OrbitControls work in
    // three.js's own y-up frame, where a point (x, y, z) of the base frame is (x, z, -y).
    const native = (p) => [p[0], p[2], -p[1]];
    const rig = viewer.scene_tree.find(["Cameras", "default"]).object;
    rig.position.set(0, 0, 0);
    rig.rotation.set(0, 0, 0);
    rig.scale.set(1, 1, 1);
    rig.updateMatrix();
    viewer.scene.updateMatrixWorld(true);
    const cam = viewer.camera;
    cam.fov = S.camera.fov_deg;
    cam.position.set(...native(S.camera.position_m));
    cam.updateProjectionMatrix();
    viewer.controls.target.set(...native(S.camera.target_m));
    viewer.controls.update();
    viewer.set_dirty();
  }
  placeCamera();

  // ------------------------------------------------------------------ HUD
  const fmt = (v, unit, signed) => v === null || v === undefined ? "–"
    : (signed && v > 0 ? "+" : "") + v.toFixed(2) + "\u2009" + unit;

  let shown = null;
  function showHud(h) {
    const key = JSON.stringify(h);
    if (key === shown) return;
    shown = key;
    if (!h) return;
    const level = $("cg-level");
    level.textContent = h.level;
    level.style.background = S.colours[h.level];
    level.style.color = h.level === "WARN" ? "#202020" : "#ffffff";
    $("cg-kind").textContent = h.kind ? h.kind : "";
    $("cg-kind").style.display = h.kind ? "" : "none";
    $("cg-reason").textContent = (h.mocap_unsigned ? "mocap UNSIGNED (allow_unsigned) \u00b7 " : "") + (h.reason || "");
    $("cg-pair").textContent = h.body && h.link ? h.body + " \u2194 " + h.link : "no pair assessed";
    $("cg-t").textContent = h.t === null ? "–" : h.t.toFixed(2) + "\u2009s";
    $("cg-d").textContent = fmt(h.d, "m", false);
    $("cg-dha").textContent = fmt(h.d_ha, "m", false);
    $("cg-dps").textContent = fmt(h.d_ps, "m", false);
    $("cg-va").textContent = fmt(h.v_a, "m/s", true);
    // each worker's own level (what the worker's bracelet says), as the monitor decided it
    const workers = $("cg-workers");
    workers.replaceChildren(...(h.workers || []).map(([name, lv]) => {
      const row = document.createElement("span");
      row.className = "cg-worker";
      row.dataset.worker = name;
      row.dataset.level = lv;
      const badge = document.createElement("span");
      badge.className = "cg-worker-level";
      badge.textContent = lv;
      badge.style.background = S.colours[lv];
      badge.style.color = lv === "WARN" ? "#202020" : "#ffffff";
      row.append(document.createTextNode(name + " "), badge);
      return row;
    }));
  }

  // ------------------------------------------------------------------ timeline (recordings)
  const anim = viewer.animator;
  let activated = false;
  function now() {
    return anim.actions.length ? anim.actions.reduce((m, a) => Math.max(m, a.time), 0) : 0;
  }
  function seek(t) {
    if (!activated && anim.actions.length) {
      anim.play();
      anim.pause();
      activated = true;
    }
    anim.seek(t);
    anim.display_progress(t);
  }
  const meshcatSeek = anim.seek.bind(anim);
  anim.seek = (t) => { meshcatSeek(t); anim.display_progress(t); };

  const canvas = $("cg-timeline-canvas");
  const geom = { left: 70, right: 16, top: 10, plotH: 0, stripH: 18, gap: 8 };
  function drawTimeline() {
    if (!timeline) return;
    const W = canvas.clientWidth, H = canvas.clientHeight;
    const dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(W * dpr) || canvas.height !== Math.round(H * dpr)) {
      canvas.width = Math.round(W * dpr);
      canvas.height = Math.round(H * dpr);
    }
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, W, H);
    g.font = "12px sans-serif";
    const n = timeline.t.length, T = timeline.t[n - 1] || 1;
    const x0 = geom.left, x1 = W - geom.right;
    const bottomAxis = 22;
    geom.plotH = H - geom.top - geom.stripH - geom.gap - bottomAxis;
    const yTop = geom.top, yBot = yTop + geom.plotH;
    const dMax = timeline.d_max_m;
    const X = (t) => x0 + (t / T) * (x1 - x0);
    const Y = (d) => yBot - Math.min(Math.max(d / dMax, 0), 1) * geom.plotH;
    // axes
    g.strokeStyle = "#c8c8c8"; g.fillStyle = "#333"; g.lineWidth = 1;
    g.textAlign = "right"; g.textBaseline = "middle";
    for (const d of timeline.d_ticks_m) {
      g.beginPath(); g.moveTo(x0, Y(d)); g.lineTo(x1, Y(d)); g.stroke();
      g.fillText(d.toFixed(1) + " m", x0 - 6, Y(d));
    }
    g.textAlign = "center"; g.textBaseline = "top";
    for (const t of timeline.t_ticks_s) {
      g.fillText(t.toFixed(t < 10 && T < 10 ? 1 : 0) + " s", X(t), H - bottomAxis + 4);
    }
    // curves
    const curve = (ys, colour, dash, width) => {
      g.strokeStyle = colour; g.setLineDash(dash); g.lineWidth = width; g.beginPath();
      let pen = false;
      for (let i = 0; i < n; i++) {
        const v = ys[i];
        if (v === null) { pen = false; continue; }
        if (pen) g.lineTo(X(timeline.t[i]), Y(v)); else g.moveTo(X(timeline.t[i]), Y(v));
        pen = true;
      }
      g.stroke(); g.setLineDash([]);
    };
    curve(timeline.d_ha, S.style.d_ha.colour, S.style.d_ha.dash, 1.5);
    curve(timeline.d_ps, S.style.psd.colour, S.style.psd.dash, 1.5);
    curve(timeline.nearest, S.style.distance.colour, [], 2);
    // level strip (fail-safe STOP hatched)
    const yS = yBot + geom.gap;
    for (let i = 0; i < n; i++) {
      const a = X(timeline.t[i]), b = i + 1 < n ? X(timeline.t[i + 1]) : x1;
      const level = timeline.level[i];
      g.fillStyle = S.colours[level];
      g.fillRect(a, yS, Math.max(b - a, 1), geom.stripH);
      if (timeline.fail_safe[i]) {
        g.fillStyle = "rgba(255,255,255,0.55)";
        for (let y = 0; y < geom.stripH; y += 6) g.fillRect(a, yS + y, Math.max(b - a, 1), 3);
      }
    }
    g.fillStyle = "#333"; g.textAlign = "right"; g.textBaseline = "middle";
    g.fillText("level", x0 - 6, yS + geom.stripH / 2);
    // cursor
    const t = now(), xc = X(Math.min(Math.max(t, 0), T));
    g.strokeStyle = "#000"; g.lineWidth = 1.5;
    g.beginPath(); g.moveTo(xc, yTop); g.lineTo(xc, yS + geom.stripH); g.stroke();
  }
  if (timeline) {
    canvas.addEventListener("click", (ev) => {
      const r = canvas.getBoundingClientRect();
      const x = ev.clientX - r.left;
      const T = timeline.t[timeline.t.length - 1] || 1;
      const f = (x - geom.left) / (r.width - geom.left - geom.right);
      seek(Math.min(Math.max(f, 0), 1) * T);
    });
  }

  function liveHud() {
    const node = viewer.scene_tree.find(["meshcat", "coboguider", "hud"]).object;
    return node.hud || null;
  }
  function frameHud() {
    const t = now();
    const i = Math.min(Math.max(Math.round(t / timeline.frame_s), 0), timeline.hud.length - 1);
    return timeline.hud[i];
  }
  function tick() {
    showHud(timeline ? frameHud() : liveHud());
    drawTimeline();
    requestAnimationFrame(tick);
  }
  window.coboguider = { seek, now, placeCamera };
  tick();
})();
