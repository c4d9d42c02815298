// The UMIRobot widget view: meshcat's own three.js viewer fed over the widget's comm.
// The Python side (umirobot_edu/ui/widget_view.py) sends: "bundle" (meshcat's viewer script, once
// per page and kernel, to a page that asked), "scene" (to one view: meshcat's msgpack commands,
// then one frame naming every moving node), "batch" (meshcat's msgpack commands, one per buffer)
// and "frame" (one buffer: the transforms that changed, decoded by umirobotDecodeFrame, defined
// above this file in the widget's module by umirobot_edu/viz/frames.py). The kinematics stays in
// Python: this file only loads meshcat's viewer and applies what it is sent.

const PAGE = (globalThis.__umirobotPage ??= Math.random().toString(36).slice(2));

function meshcatState() {
  // one per page: meshcat's viewer script is loaded once, whichever widget's kernel sent it
  if (!globalThis.__umirobotMeshcat) {
    let resolve, reject;
    const promise = new Promise((res, rej) => { resolve = res; reject = rej; });
    globalThis.__umirobotMeshcat = { promise, resolve, reject, loading: false };
    if (globalThis.MeshCat && globalThis.MeshCat.Viewer) resolve(globalThis.MeshCat);
  }
  return globalThis.__umirobotMeshcat;
}

function loadBundle(source) {
  // meshcat ships a classic UMD bundle, not an ES module: run it once per page as a script.
  // The wrapper hides any AMD `define`/CommonJS globals so the bundle sets window.MeshCat.
  const state = meshcatState();
  if (state.loading || (globalThis.MeshCat && globalThis.MeshCat.Viewer)) return;
  state.loading = true;
  const wrapped = "(function (define, exports, module) {\n" + source + "\n}).call(self);";
  const url = URL.createObjectURL(new Blob([wrapped], { type: "text/javascript" }));
  const script = document.createElement("script");
  script.src = url;
  script.onload = () => {
    URL.revokeObjectURL(url);
    globalThis.MeshCat ? state.resolve(globalThis.MeshCat) : state.reject(new Error("meshcat's viewer did not define MeshCat"));
  };
  script.onerror = () => state.reject(new Error("meshcat's viewer script failed to load"));
  document.head.appendChild(script);
}

function initialize({ model }) {
  // Per model, not per view. The bundle must load even if the view that asked for it is gone. And the
  // kernel answers a view's "hello" only between cells: while a cell runs (Run All reaching a control
  // loop) it cannot, so after each display it also sends the scene to every view ("to": "*"); the model
  // keeps it, and the frames since merged into one (the latest matrix per node), for views that render later.
  const store = { scene: null, names: new Map(), mats: new Map(), commands: [] };
  model.__umirobot = store;
  const onMessage = (msg, buffers) => {
    if (msg.type === "bundle" && buffers.length === 1) {
      const b = buffers[0];
      loadBundle(new TextDecoder().decode(new Uint8Array(b.buffer, b.byteOffset, b.byteLength)));
    } else if (msg.type === "scene" && msg.to === "*") {
      store.scene = buffers;
      store.names.clear(); store.mats.clear(); store.commands = [];
    } else if (msg.type === "frame" && store.scene !== null && buffers.length === 1) {
      const frame = umirobotDecodeFrame(buffers[0]);
      if (frame === null) return;
      for (const [id, path] of frame.names) store.names.set(id, path);
      frame.ids.forEach((id, i) => store.mats.set(id, frame.mats[i]));
      if (frame.commands.length) store.commands = frame.commands.map((c) => c.slice());  // the trail: the latest line
    } else if (msg.type === "batch" && store.scene !== null) {
      store.scene = store.scene.slice(0, -1).concat(buffers, store.scene.slice(-1));  // after the scene, before its frame
    }
  };
  model.on("msg:custom", onMessage);
  return () => model.off("msg:custom", onMessage);
}

async function render({ model, el }) {
  const box = document.createElement("div");  // positioned, so meshcat's menu stays inside the cell
  box.style.cssText = "position: relative; width: 100%; overflow: hidden";
  const pane = document.createElement("div");
  pane.style.cssText = `width: 100%; height: ${model.get("height")}px`;
  box.appendChild(pane);
  el.appendChild(box);
  el.classList.add("umirobot-widget-view");

  const id = Math.random().toString(36).slice(2);
  const paths = new Map();  // frame node id -> meshcat path
  let viewer = null;
  let ready = false;  // the scene arrived: frames before it are superseded by the scene's own frame
  let waiting = [];   // messages that came before meshcat's viewer existed, in order
  let commands = 0, batches = 0, frames = 0;
  const count = () => {  // read by the browser tests and the benchmarks
    el.dataset.commands = String(commands);
    el.dataset.batches = String(batches);
    el.dataset.frames = String(frames);
  };
  const applyCommands = (buffers) => {
    for (const b of buffers) viewer.handle_command_bytearray(new Uint8Array(b.buffer, b.byteOffset, b.byteLength));
    commands += buffers.length;
  };
  const applyFrame = (b) => {
    const frame = umirobotDecodeFrame(b);
    if (frame === null) { console.warn("umirobot widget view: a malformed frame was dropped"); return false; }
    commands += umirobotApplyFrame(viewer, paths, frame) + frame.commands.length;
    return true;
  };
  const handle = (msg, buffers) => {
    if (msg.type === "scene" && (msg.to === id || (msg.to === "*" && !ready))) {
      applyCommands(buffers.slice(0, -1));  // the scene drawn before this view existed
      if (buffers.length) applyFrame(buffers[buffers.length - 1]);  // every moving node, latest matrices
      ready = true;
      batches += 1;
      el.dataset.ready = "1";
    } else if (msg.type === "batch") {
      applyCommands(buffers);
      batches += 1;
    } else if (msg.type === "frame" && ready && buffers.length === 1) {
      if (applyFrame(buffers[0])) { frames += 1; batches += 1; }
    }
    count();
  };
  let sceneSeen = false;
  const onMessage = (msg, buffers) => {
    if (msg.type === "bundle" || (msg.type === "scene" && msg.to !== id && msg.to !== "*")) return;
    if (viewer !== null) { handle(msg, buffers); return; }
    // meshcat's viewer is still loading: keep what comes from this view's scene on, in order
    if (msg.type === "scene") { sceneSeen = true; waiting = []; }  // it holds everything sent before it
    if (sceneSeen && waiting.length < 4096) waiting.push([msg, buffers]);
  };
  model.on("msg:custom", onMessage);
  const state = meshcatState();
  model.send({ type: "hello", id, page: PAGE, bundle: !(globalThis.MeshCat && globalThis.MeshCat.Viewer) });

  const MeshCat = await state.promise;
  viewer = new MeshCat.Viewer(pane);
  // meshcat sizes its canvas to the window's height; a cell has its own height
  const setSize = viewer.set_3d_pane_size.bind(viewer);
  viewer.set_3d_pane_size = (w, h) => setSize(w ?? Math.max(pane.offsetWidth, 1), h ?? Math.max(pane.offsetHeight, 1));
  const resize = new ResizeObserver(() => viewer.set_3d_pane_size());
  resize.observe(pane);
  viewer.set_3d_pane_size();
  const store = model.__umirobot;
  if (!sceneSeen && store && store.scene !== null) {  // rendered after the kernel's broadcast: what the model kept
    handle({ type: "scene", to: id }, store.scene);
    umirobotApplyFrame(viewer, paths, { names: [...store.names], ids: [...store.mats.keys()],
                                        mats: [...store.mats.values()], commands: store.commands });
  }
  for (const [msg, buffers] of waiting) handle(msg, buffers);
  waiting = [];
  el.__umirobotViewer = viewer;
  return () => {
    model.off("msg:custom", onMessage);
    resize.disconnect();
    if (viewer.renderer) viewer.renderer.dispose();
  };
}

export default { initialize, render };
