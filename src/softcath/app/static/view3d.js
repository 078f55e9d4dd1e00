// 3-D view of the end-effector: the backbone polyline and the three muscles,
// drawn with a hand-written perspective projection on a 2-D canvas (no library).
//
// Frames (docs/architecture.md): base at the origin, z along the un-actuated
// axis toward the tip, x/y the front-view plane. The view shows z up.

export const MUSCLE_COLORS = { R: "#e5484d", G: "#30a46c", B: "#3e8ef7" };

const DEG = Math.PI / 180;

// Rotate vector v about unit axis k by angle a (Rodrigues).
function rotate(v, k, a) {
  const c = Math.cos(a), s = Math.sin(a);
  const d = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
  const x = [k[1] * v[2] - k[2] * v[1], k[2] * v[0] - k[0] * v[2], k[0] * v[1] - k[1] * v[0]];
  return [0, 1, 2].map(i => v[i] * c + x[i] * s + k[i] * d * (1 - c));
}
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const norm = a => Math.hypot(a[0], a[1], a[2]);
const unit = a => { const n = norm(a) || 1; return [a[0] / n, a[1] / n, a[2] / n]; };
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];

// Muscle polylines beside the backbone: each node's cross-section frame is
// carried along the backbone by parallel transport (the smallest rotation
// from one tangent to the next), so the muscles do not twist in the drawing.
export function musclePolylines(backbone, offsetMm, anglesDeg) {
  const n = backbone.length;
  const lines = anglesDeg.map(() => []);
  if (n < 2) return lines;
  let t = unit(sub(backbone[1], backbone[0]));
  let e1 = unit(sub([1, 0, 0], t.map(v => v * t[0])));
  let e2 = cross(t, e1);
  for (let k = 0; k < n; k++) {
    if (k > 0) {
      const tn = unit(sub(backbone[Math.min(k + 1, n - 1)], backbone[k - 1]));
      const axis = cross(t, tn);
      const s = norm(axis);
      if (s > 1e-12) {
        const ang = Math.atan2(s, dot(t, tn));
        const ax = axis.map(v => v / s);
        e1 = rotate(e1, ax, ang);
        e2 = rotate(e2, ax, ang);
      }
      t = tn;
    }
    const p = backbone[k];
    anglesDeg.forEach((a, i) => {
      const c = Math.cos(a * DEG) * offsetMm, s = Math.sin(a * DEG) * offsetMm;
      lines[i].push([p[0] + c * e1[0] + s * e2[0], p[1] + c * e1[1] + s * e2[1],
                     p[2] + c * e1[2] + s * e2[2]]);
    });
  }
  return lines;
}

export class View3D {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.design = null;
    this.state = null;
    this.trail = [];
    this.resetView();
    this.tipScreen = null;
    this.frames = 0;
    this._drag = null;
    canvas.addEventListener("pointerdown", e => {
      this._drag = { x: e.clientX, y: e.clientY, yaw: this.yaw, pitch: this.pitch };
      canvas.setPointerCapture(e.pointerId);
    });
    canvas.addEventListener("pointermove", e => {
      if (!this._drag) return;
      this.yaw = this._drag.yaw - (e.clientX - this._drag.x) * 0.01;
      this.pitch = Math.max(-1.45, Math.min(1.45, this._drag.pitch + (e.clientY - this._drag.y) * 0.01));
    });
    const end = () => { this._drag = null; };
    canvas.addEventListener("pointerup", end);
    canvas.addEventListener("pointercancel", end);
    canvas.addEventListener("wheel", e => {
      e.preventDefault();
      this.zoom = Math.max(0.4, Math.min(4, this.zoom * Math.exp(-e.deltaY * 0.001)));
    }, { passive: false });
    canvas.addEventListener("dblclick", () => this.resetView());
  }

  resetView() { this.yaw = 35 * DEG; this.pitch = 22 * DEG; this.zoom = 1; }

  setDesign(design) { this.design = design; }

  setState(state) {
    this.state = state;
    const tip = state.tip_mm;
    if (tip && tip[0] !== null) {
      this.trail.push(tip);
      if (this.trail.length > 240) this.trail.shift();
    }
  }

  // World (mm) to screen (px) and depth; z up, yaw about z, pitch about screen x.
  project(p) {
    const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw);
    const x1 = cy * p[0] - sy * p[1];
    const y1 = sy * p[0] + cy * p[1];
    const z1 = p[2] - this.zMid;
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const up = z1 * cp + y1 * sp;
    const depth = y1 * cp - z1 * sp;
    const f = this.dist / (this.dist + depth);
    return [this.cx + this.scale * f * x1, this.cy - this.scale * f * up, depth];
  }

  _resize() {
    const c = this.canvas, dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * dpr));
    const h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    return [w, h, dpr];
  }

  _line(pts, color, width, dash) {
    const ctx = this.ctx;
    if (pts.length < 2) return;
    ctx.beginPath();
    ctx.setLineDash(dash || []);
    ctx.strokeStyle = color;
    ctx.lineWidth = width;
    pts.forEach((p, i) => { const s = this.project(p); i ? ctx.lineTo(s[0], s[1]) : ctx.moveTo(s[0], s[1]); });
    ctx.stroke();
    ctx.setLineDash([]);
  }

  _dot(p, r, fill, stroke) {
    const s = this.project(p), ctx = this.ctx;
    ctx.beginPath();
    ctx.arc(s[0], s[1], r, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = 2; ctx.stroke(); }
    return s;
  }

  draw() {
    const [w, h, dpr] = this._resize();
    const ctx = this.ctx;
    ctx.clearRect(0, 0, w, h);
    const L = this.design ? this.design.backbone_length_mm : 45;
    this.zMid = L * 0.45;
    this.dist = 6 * L;
    this.cx = w / 2;
    this.cy = h / 2;
    this.scale = this.zoom * Math.min(w, h) / (1.9 * L);
    const R = L * 0.75;

    // Base plane: a grid of 10 mm squares and the x/y axes.
    for (let g = -R; g <= R + 1e-9; g += 10) {
      this._line([[g, -R, 0], [g, R, 0]], "#1f2a36", 1 * dpr);
      this._line([[-R, g, 0], [R, g, 0]], "#1f2a36", 1 * dpr);
    }
    // Axes in neutral tones: red and green are the muscles R and G.
    this._line([[0, 0, 0], [R, 0, 0]], "#9aa7b6", 1.5 * dpr);
    this._line([[0, 0, 0], [0, R, 0]], "#9aa7b6", 1.5 * dpr, [6 * dpr, 3 * dpr]);
    this._line([[0, 0, 0], [0, 0, L * 1.15]], "#446", 1.5 * dpr, [4 * dpr, 4 * dpr]);
    ctx.fillStyle = "#8c9aab";
    ctx.font = `${11 * dpr}px system-ui, sans-serif`;
    const lx = this.project([R + 3, 0, 0]), ly = this.project([0, R + 3, 0]), lz = this.project([0, 0, L * 1.2]);
    ctx.fillText("x", lx[0], lx[1]); ctx.fillText("y", ly[0], ly[1]); ctx.fillText("z", lz[0], lz[1]);

    const st = this.state;
    this.tipScreen = null;
    if (st && st.backbone_mm && st.backbone_mm.length >= 2) {
      const bb = st.backbone_mm;
      // Shadow of the backbone on the base plane helps read the bend direction.
      this._line(bb.map(p => [p[0], p[1], 0]), "#2e3b4a", 3 * dpr);
      // Target and reached point on the base plane (front-view coordinates).
      if (st.target_mm && st.target_mm[0] !== null) {
        const t = [st.target_mm[0], st.target_mm[1], 0];
        const s = this.project(t);
        ctx.strokeStyle = "#f5b342"; ctx.lineWidth = 2 * dpr;
        ctx.beginPath(); ctx.moveTo(s[0] - 6 * dpr, s[1]); ctx.lineTo(s[0] + 6 * dpr, s[1]);
        ctx.moveTo(s[0], s[1] - 6 * dpr); ctx.lineTo(s[0], s[1] + 6 * dpr); ctx.stroke();
      }
      if (st.reached_mm && st.reached_mm[0] !== null) this._dot([st.reached_mm[0], st.reached_mm[1], 0], 3 * dpr, "#fff");
      if (this.trail.length > 1) this._line(this.trail, "rgba(143,211,255,0.35)", 1.5 * dpr);

      const d = this.design || { muscle_offset_mm: 4.5, muscle_angles_deg: [307.5, 219, 75], muscles: ["R", "G", "B"] };
      const muscles = musclePolylines(bb, d.muscle_offset_mm, d.muscle_angles_deg);
      // Painter's order: muscles behind the backbone first, then the backbone, then those in front.
      const depthOf = line => line.reduce((a, p) => a + this.project(p)[2], 0) / line.length;
      const bbDepth = depthOf(bb);
      const order = muscles.map((line, i) => [depthOf(line), i]).sort((a, b) => b[0] - a[0]);
      const pressures = st.measured_kpa || [0, 0, 0];
      const pmax = (this.design && this.design.max_pressure_kpa) || 827;
      const drawMuscle = i => {
        const name = d.muscles[i];
        const p = pressures[i] || 0;
        const width = (3 + 3 * Math.min(1, Math.max(0, p / pmax))) * dpr;  // thicker when inflated
        this._line(muscles[i], MUSCLE_COLORS[name], width);
      };
      order.filter(([z]) => z >= bbDepth).forEach(([, i]) => drawMuscle(i));
      this._line(bb, "#d9e1ea", 4 * dpr);
      order.filter(([z]) => z < bbDepth).forEach(([, i]) => drawMuscle(i));
      // Rings where the muscles are fixed: base and tip discs.
      [0, bb.length - 1].forEach(k => {
        const ring = muscles.map(m => m[k]);
        this._line([...ring, ring[0]], "#6b7b8e", 2 * dpr);
      });
      const tip = st.tip_mm && st.tip_mm[0] !== null ? st.tip_mm : bb[bb.length - 1];
      this.tipScreen = this._dot(tip, 5 * dpr, "#8fd3ff", "#0c1117");
    } else {
      ctx.fillStyle = "#8c9aab";
      ctx.fillText("waiting for the control loop…", 12 * dpr, 20 * dpr);
    }
    this.frames += 1;
  }
}
