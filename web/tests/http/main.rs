//! rig-web over real HTTP: a real axum server on 127.0.0.1 port 0, serving a fake backend that
//! records every call (with who made it) and answers control calls from a queue, talked to by a
//! real HTTP client (and by raw sockets where a client would tidy the request up). They prove the
//! guards (401 on every mutating endpoint without the token, STOP without it, reads by
//! configuration, no CORS unless configured, control requests logged with who and never the
//! token), the errors (404 for ids that are not integers and traversal paths, 413 for a 10 MB
//! body, 400 naming the field, 409 with what is running), the JSON shapes of the issue, the live
//! stream (order, `t_s`, a stalled client dropped and told while the publisher never waits and
//! the other client gets everything; closing the hub ends every response), the pages (embedded
//! assets only) and the SVG plots.

mod api;
mod auth;
mod errors;
mod live;
mod pages;
mod plots;
mod support;
