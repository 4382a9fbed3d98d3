// rigd dashboard: what every page shares. The API token (pasted once, kept in this browser's
// localStorage, sent as a Bearer header), JSON calls, the live stream (fetch-based SSE, so the
// token can go with it), STOP, messages and small DOM helpers. No build step, no CDN.
"use strict";

window.Rig = (function () {
  const TOKEN_KEY = "rigd.token";
  const Rig = {};

  Rig.token = function () {
    try {
      return localStorage.getItem(TOKEN_KEY) || "";
    } catch (e) {
      return "";
    }
  };

  function headers(extra) {
    const h = Object.assign({}, extra || {});
    const t = Rig.token();
    if (t) h["Authorization"] = "Bearer " + t;
    return h;
  }
  Rig.headers = headers;

  // fetch JSON; throws an Error with .status, .field and .body on a non-2xx reply.
  Rig.api = async function (path, opts) {
    opts = opts || {};
    const init = { method: opts.method || "GET", cache: "no-store" };
    if (opts.body !== undefined) {
      init.headers = headers({ "Content-Type": "application/json" });
      init.body = JSON.stringify(opts.body);
    } else {
      init.headers = headers();
    }
    const r = await fetch(path, init);
    const text = await r.text();
    let data = null;
    if (text) {
      try {
        data = JSON.parse(text);
      } catch (e) {
        data = text;
      }
    }
    if (!r.ok) {
      const msg = data && typeof data === "object" && data.error ? data.error : r.status + " " + r.statusText;
      const err = new Error(msg);
      err.status = r.status;
      err.field = data && typeof data === "object" ? data.field : null;
      err.body = data;
      throw err;
    }
    return data;
  };

  Rig.blob = async function (path) {
    const r = await fetch(path, { headers: headers(), cache: "no-store" });
    if (!r.ok) {
      let msg = r.status + " " + r.statusText;
      try {
        const body = await r.json();
        if (body && body.error) msg = body.error;
      } catch (e) {
        /* not JSON */
      }
      const err = new Error(msg);
      err.status = r.status;
      throw err;
    }
    return r.blob();
  };

  Rig.message = function (text, kind) {
    const el = document.getElementById("message");
    if (!el) return;
    el.textContent = text;
    el.dataset.kind = kind || "ok";
  };

  Rig.fail = function (e) {
    let text = e && e.message ? e.message : String(e);
    if (e && e.status === 401) text += " (paste the token under “API token”)";
    Rig.message(text, "error");
  };

  Rig.el = function (tag, attrs) {
    const e = document.createElement(tag);
    const a = attrs || {};
    for (const k of Object.keys(a)) {
      const v = a[k];
      if (v === null || v === undefined || v === false) continue;
      if (k === "text") e.textContent = String(v);
      else if (k === "class") e.className = v;
      else e.setAttribute(k, v === true ? "" : String(v));
    }
    for (let i = 2; i < arguments.length; i++) {
      const c = arguments[i];
      if (c === null || c === undefined) continue;
      e.append(c instanceof Node ? c : document.createTextNode(String(c)));
    }
    return e;
  };

  Rig.num = function (x, digits) {
    if (x === null || x === undefined || typeof x !== "number" || !isFinite(x)) return "–";
    return x.toFixed(digits === undefined ? 1 : digits);
  };

  Rig.p = function (p) {
    if (typeof p !== "number" || !isFinite(p)) return "–";
    if (p < 0.001) return "< 0.001";
    return p.toFixed(3);
  };

  Rig.utc = function (unixS) {
    if (typeof unixS !== "number" || !isFinite(unixS)) return "–";
    return new Date(unixS * 1000).toISOString().replace("T", " ").replace(/\.\d+Z$/, "Z");
  };

  Rig.duration = function (s) {
    if (typeof s !== "number" || !isFinite(s) || s < 0) return "–";
    s = Math.round(s);
    const h = Math.floor(s / 3600);
    const m = Math.floor((s % 3600) / 60);
    const r = s % 60;
    if (h > 0) return h + " h " + String(m).padStart(2, "0") + " min";
    if (m > 0) return m + " min " + String(r).padStart(2, "0") + " s";
    return r + " s";
  };

  // A campaign control action (pause, pause-now, resume, abort, confirm-load).
  Rig.control = async function (campaignId, action) {
    try {
      const r = await Rig.api("/api/campaigns/" + encodeURIComponent(campaignId) + "/" + action, {
        method: "POST",
      });
      Rig.message(action + ": " + (r && r.message ? r.message : "accepted"), "ok");
      document.dispatchEvent(new CustomEvent("rig-refresh"));
      return r;
    } catch (e) {
      Rig.fail(e);
      return null;
    }
  };

  // Show an SVG plot fetched with the token in an <img> (via a blob URL).
  Rig.loadPlot = async function (figure) {
    const img = figure.querySelector("img");
    const src = figure.dataset.src;
    if (!img || !src) return;
    try {
      const blob = await Rig.blob(src);
      const url = URL.createObjectURL(blob);
      img.onload = function () {
        if (img.dataset.url) URL.revokeObjectURL(img.dataset.url);
        img.dataset.url = url;
        figure.dataset.loaded = "true";
      };
      img.src = url;
    } catch (e) {
      figure.dataset.loaded = "error";
      img.alt = "plot unavailable: " + e.message;
    }
  };

  // Downloads: with a token stored, fetch with it and save the blob; else the plain link.
  // The blob's own link (clicked below) is left to the browser.
  document.addEventListener("click", async function (ev) {
    const a = ev.target.closest ? ev.target.closest("a[download]") : null;
    if (!a || !Rig.token() || a.protocol === "blob:") return;
    ev.preventDefault();
    try {
      const blob = await Rig.blob(a.getAttribute("href"));
      const url = URL.createObjectURL(blob);
      const tmp = Rig.el("a", { href: url, download: a.getAttribute("download") || "" });
      document.body.append(tmp);
      tmp.click();
      tmp.remove();
      setTimeout(function () {
        URL.revokeObjectURL(url);
      }, 10000);
      Rig.message("downloaded " + (a.getAttribute("download") || a.getAttribute("href")), "ok");
    } catch (e) {
      Rig.fail(e);
    }
  });

  // The live stream: Server-Sent Events read through fetch (EventSource cannot send the
  // token), reconnecting with a growing pause. onEvent(name, data) for each event.
  Rig.live = function (onEvent) {
    let delayMs = 1000;
    const conn = document.getElementById("connection");
    function setState(s) {
      if (conn) conn.dataset.state = s;
    }
    function dispatch(name, text) {
      let data;
      try {
        data = JSON.parse(text);
      } catch (e) {
        return;
      }
      try {
        onEvent(name, data);
      } catch (e) {
        Rig.fail(e);
      }
    }
    async function connect() {
      try {
        const r = await fetch("/api/live", {
          headers: headers({ Accept: "text/event-stream" }),
          cache: "no-store",
        });
        if (r.status === 401) {
          setState("closed");
          Rig.message("the live stream needs the API token", "error");
          delayMs = 10000;
        } else if (r.ok && r.body) {
          setState("open");
          delayMs = 1000;
          const reader = r.body.getReader();
          const decoder = new TextDecoder();
          let buf = "";
          let name = "message";
          let data = [];
          for (;;) {
            const chunk = await reader.read();
            if (chunk.done) break;
            buf += decoder.decode(chunk.value, { stream: true });
            let i;
            while ((i = buf.indexOf("\n")) >= 0) {
              let line = buf.slice(0, i);
              buf = buf.slice(i + 1);
              if (line.endsWith("\r")) line = line.slice(0, -1);
              if (line === "") {
                if (data.length) dispatch(name, data.join("\n"));
                name = "message";
                data = [];
                continue;
              }
              if (line[0] === ":") continue;
              const c = line.indexOf(":");
              const field = c < 0 ? line : line.slice(0, c);
              let value = c < 0 ? "" : line.slice(c + 1);
              if (value[0] === " ") value = value.slice(1);
              if (field === "event") name = value;
              else if (field === "data") data.push(value);
            }
          }
        }
      } catch (e) {
        /* the network went away: reconnect below */
      }
      setState("closed");
      setTimeout(connect, delayMs);
      delayMs = Math.min(delayMs * 2, 10000);
    }
    connect();
  };

  function showToken() {
    const s = document.getElementById("token-status");
    if (!s) return;
    const set = !!Rig.token();
    s.dataset.token = set ? "set" : "none";
    s.textContent = set ? "API token ✓" : "API token";
  }

  document.addEventListener("DOMContentLoaded", function () {
    showToken();
    const form = document.getElementById("token-form");
    if (form) {
      form.addEventListener("submit", function (ev) {
        ev.preventDefault();
        const input = document.getElementById("token-input");
        const v = input.value.trim();
        try {
          if (v) localStorage.setItem(TOKEN_KEY, v);
        } catch (e) {
          Rig.fail(e);
        }
        input.value = "";
        showToken();
        Rig.message(v ? "token saved in this browser" : "no token entered", v ? "ok" : "error");
        document.dispatchEvent(new CustomEvent("rig-refresh"));
      });
    }
    const clear = document.getElementById("token-clear");
    if (clear) {
      clear.addEventListener("click", function () {
        try {
          localStorage.removeItem(TOKEN_KEY);
        } catch (e) {
          /* nothing kept */
        }
        showToken();
        Rig.message("token forgotten", "ok");
      });
    }
    const stop = document.getElementById("stop");
    if (stop) {
      stop.addEventListener("click", async function () {
        try {
          const r = await Rig.api("/api/motor/stop", { method: "POST" });
          Rig.message("STOP: " + (r && r.message ? r.message : "motor stopped"), "ok");
          document.dispatchEvent(new CustomEvent("rig-refresh"));
        } catch (e) {
          Rig.fail(e);
        }
      });
    }
  });

  return Rig;
})();
