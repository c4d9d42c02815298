// The UMIRobot widget view: meshcat's own three.js viewer fed over the widget's comm.
// The Python side (umirobot_edu/ui/widget_view.py) sends each batch of meshcat commands as
// binary buffers, one msgpack message per command, exactly the bytes meshcat's server would
// put on its WebSocket; this file only loads meshcat's viewer and hands it those bytes.

function loadMeshcat(source) {
  // meshcat ships a classic UMD bundle, not an ES module: run it once per page as a script.
  // The wrapper hides any AMD `define`/CommonJS globals so the bundle sets window.MeshCat.
  if (!globalThis.__umirobotMeshcat) {
    globalThis.__umirobotMeshcat = new Promise((resolve, reject) => {
      if (globalThis.MeshCat && globalThis.MeshCat.Viewer) { resolve(globalThis.MeshCat); return; }
      const wrapped = "(function (define, exports, module) {\n" + source + "\n}).call(self);";
      const url = URL.createObjectURL(new Blob([wrapped], { type: "text/javascript" }));
      const script = document.createElement("script");
      script.src = url;
      script.onload = () => {
        URL.revokeObjectURL(url);
        globalThis.MeshCat ? resolve(globalThis.MeshCat) : reject(new Error("meshcat's viewer did not define MeshCat"));
      };
      script.onerror = () => reject(new Error("meshcat's viewer script failed to load"));
      document.head.appendChild(script);
    });
  }
  return globalThis.__umirobotMeshcat;
}

async function render({ model, el }) {
  const MeshCat = await loadMeshcat(model.get("_meshcat_js"));
  const box = document.createElement("div");  // positioned, so meshcat's menu stays inside the cell
  box.style.cssText = "position: relative; width: 100%; overflow: hidden";
  const pane = document.createElement("div");
  pane.style.cssText = `width: 100%; height: ${model.get("height")}px`;
  box.appendChild(pane);
  el.appendChild(box);
  el.classList.add("umirobot-widget-view");

  const viewer = new MeshCat.Viewer(pane);
  // meshcat sizes its canvas to the window's height; a cell has its own height
  const setSize = viewer.set_3d_pane_size.bind(viewer);
  viewer.set_3d_pane_size = (w, h) => setSize(w ?? Math.max(pane.offsetWidth, 1), h ?? Math.max(pane.offsetHeight, 1));
  const resize = new ResizeObserver(() => viewer.set_3d_pane_size());
  resize.observe(pane);
  viewer.set_3d_pane_size();

  const id = Math.random().toString(36).slice(2);
  let commands = 0;
  let batches = 0;
  const apply = (buffers) => {
    for (const b of buffers) {
      viewer.handle_command_bytearray(new Uint8Array(b.buffer, b.byteOffset, b.byteLength));
    }
    commands += buffers.length;
    batches += 1;
    el.dataset.commands = String(commands);  // read by the browser test and the benchmark
    el.dataset.batches = String(batches);
  };
  const onMessage = (msg, buffers) => {
    if (msg.type === "batch") {
      apply(buffers);
    } else if (msg.type === "scene" && msg.to === id) {
      apply(buffers);  // the scene drawn before this view existed
      el.dataset.ready = "1";
    }
  };
  model.on("msg:custom", onMessage);
  model.send({ type: "hello", id });
  el.__umirobotViewer = viewer;
  return () => {
    model.off("msg:custom", onMessage);
    resize.disconnect();
    if (viewer.renderer) viewer.renderer.dispose();
  };
}

export default { render };
