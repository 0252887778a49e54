//! PNG figures of runs, like the paper's Figs. 4-6 and 14 (plotters, bitmap
//! backend). Each figure overlays every run it is given on the same axes.
//!
//! It writes only the files the caller names; it must not run simulations.
