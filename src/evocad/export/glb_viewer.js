// evocad's self-contained GLB viewer (WebGL 1, no dependencies): draws the mesh nodes of a glTF binary
// with their base colours, z up; drag to orbit, wheel to zoom, double-click to refit.
(function () {
  "use strict";
  function mul(a, b) { const o = new Float32Array(16); for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) { let s = 0; for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k]; o[c * 4 + r] = s; } return o; }
  function persp(fovy, aspect, near, far) { const f = 1 / Math.tan(fovy / 2), o = new Float32Array(16); o[0] = f / aspect; o[5] = f; o[10] = (far + near) / (near - far); o[11] = -1; o[14] = 2 * far * near / (near - far); return o; }
  function lookAt(e, c, u) {
    const z = norm([e[0] - c[0], e[1] - c[1], e[2] - c[2]]), x = norm(cross(u, z)), y = cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, e), -dot(y, e), -dot(z, e), 1]);
  }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function parseGlb(buf) {
    const dv = new DataView(buf);
    if (dv.getUint32(0, true) !== 0x46546C67) throw new Error("not a GLB file");
    const jlen = dv.getUint32(12, true);
    const json = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 20, jlen)));
    const boff = 20 + jlen + 8;
    return { json: json, bin: buf.slice(boff, boff + dv.getUint32(20 + jlen, true)) };
  }
  function compile(gl, type, src) { const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s); if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s)); return s; }
  const VS = "attribute vec3 p; attribute vec3 n; uniform mat4 mvp; uniform mat4 model; varying vec3 vn;" +
    "void main(){ vn = mat3(model) * n; gl_Position = mvp * vec4(p, 1.0); }";
  const FS = "precision mediump float; varying vec3 vn; uniform vec4 color;" +
    "void main(){ vec3 l = normalize(vec3(0.35, 0.25, 0.9)); float d = abs(dot(normalize(vn), l));" +
    " vec3 c = color.rgb * (0.35 + 0.65 * d); gl_FragColor = vec4(pow(c, vec3(1.0/2.2)), 1.0); }";
  function view(canvas, b64) {
    const raw = atob(b64), bytes = new Uint8Array(raw.length);
    for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
    const glb = parseGlb(bytes.buffer), g = glb.json;
    const gl = canvas.getContext("webgl", { antialias: true, preserveDrawingBuffer: true });
    if (!gl) throw new Error("WebGL is not available");
    const prog = gl.createProgram();
    gl.attachShader(prog, compile(gl, gl.VERTEX_SHADER, VS)); gl.attachShader(prog, compile(gl, gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog); gl.useProgram(prog);
    const loc = { p: gl.getAttribLocation(prog, "p"), n: gl.getAttribLocation(prog, "n"), mvp: gl.getUniformLocation(prog, "mvp"),
      model: gl.getUniformLocation(prog, "model"), color: gl.getUniformLocation(prog, "color") };
    function buffer(acc) {
      const a = g.accessors[acc], v = g.bufferViews[a.bufferView], b = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(glb.bin, v.byteOffset + (a.byteOffset || 0), a.count * 3), gl.STATIC_DRAW);
      return { buf: b, count: a.count, min: a.min, max: a.max };
    }
    const meshes = g.meshes.map(function (m) {
      const pr = m.primitives[0], mat = g.materials[pr.material] || {};
      const c = ((mat.pbrMetallicRoughness || {}).baseColorFactor) || [0.6, 0.6, 0.6, 1];
      return { pos: buffer(pr.attributes.POSITION), nor: buffer(pr.attributes.NORMAL), color: c };
    });
    const items = [], lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    function walk(i, parent) {
      const nd = g.nodes[i], m = nd.matrix ? mul(parent, new Float32Array(nd.matrix)) : parent;
      if (nd.mesh !== undefined) {
        const me = meshes[nd.mesh]; items.push({ mesh: me, model: m });
        for (let k = 0; k < 8; k++) {
          const q = [k & 1 ? me.pos.max[0] : me.pos.min[0], k & 2 ? me.pos.max[1] : me.pos.min[1], k & 4 ? me.pos.max[2] : me.pos.min[2]];
          for (let j = 0; j < 3; j++) { const w = m[j] * q[0] + m[4 + j] * q[1] + m[8 + j] * q[2] + m[12 + j]; lo[j] = Math.min(lo[j], w); hi[j] = Math.max(hi[j], w); }
        }
      }
      (nd.children || []).forEach(function (c) { walk(c, m); });
    }
    const I = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    g.scenes[g.scene || 0].nodes.forEach(function (i) { walk(i, I); });
    const centre = [0, 1, 2].map(function (j) { return (lo[j] + hi[j]) / 2; });
    const radius = Math.max(1e-3, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2);
    const cam = { az: -0.9, el: 0.6, dist: 2.6 * radius };
    function draw() {
      const w = canvas.clientWidth || canvas.width, h = canvas.clientHeight || canvas.height;
      if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(0.96, 0.96, 0.96, 1); gl.enable(gl.DEPTH_TEST); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      const eye = [centre[0] + cam.dist * Math.cos(cam.el) * Math.cos(cam.az), centre[1] + cam.dist * Math.cos(cam.el) * Math.sin(cam.az), centre[2] + cam.dist * Math.sin(cam.el)];
      const vp = mul(persp(0.7, canvas.width / Math.max(1, canvas.height), cam.dist / 100, cam.dist * 10), lookAt(eye, centre, [0, 0, 1]));
      items.forEach(function (it) {
        gl.uniformMatrix4fv(loc.mvp, false, mul(vp, it.model)); gl.uniformMatrix4fv(loc.model, false, it.model);
        gl.uniform4fv(loc.color, it.mesh.color);
        gl.bindBuffer(gl.ARRAY_BUFFER, it.mesh.pos.buf); gl.enableVertexAttribArray(loc.p); gl.vertexAttribPointer(loc.p, 3, gl.FLOAT, false, 0, 0);
        gl.bindBuffer(gl.ARRAY_BUFFER, it.mesh.nor.buf); gl.enableVertexAttribArray(loc.n); gl.vertexAttribPointer(loc.n, 3, gl.FLOAT, false, 0, 0);
        gl.drawArrays(gl.TRIANGLES, 0, it.mesh.pos.count);
      });
    }
    let drag = null;
    canvas.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY]; });
    window.addEventListener("mouseup", function () { drag = null; });
    window.addEventListener("mousemove", function (e) {
      if (!drag) return; cam.az -= (e.clientX - drag[0]) * 0.01; cam.el = Math.max(-1.5, Math.min(1.5, cam.el + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY]; draw();
    });
    canvas.addEventListener("wheel", function (e) { e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); draw(); }, { passive: false });
    canvas.addEventListener("dblclick", function () { cam.az = -0.9; cam.el = 0.6; cam.dist = 2.6 * radius; draw(); });
    draw();
    canvas.dataset.drawn = String(items.length);
  }
  window.evocadGlbView = view;
})();
