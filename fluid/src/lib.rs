//! Grainflow's fluid solver: unresolved volume-averaged Navier–Stokes with P1–P1 finite
//! elements stabilised by PSPG/SUPG/LSIC (DESIGN.md §3). Implemented in issue 3; the crate
//! exists so that the workspace has its final shape, and depends only on `schemas`.
