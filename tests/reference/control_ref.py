"""Slow twin of :func:`fitsmc.control.control_update`: the block chain of Fig. 2 in plain Python."""

from __future__ import annotations


def control_update_ref(t, steps, params, states, bus):
    """Run the six blocks in BLOCK_ORDER on ``bus`` (a fitsmc.control.Bus); (-1, 0) or (block, code)."""
    calls = (
        lambda f, p, s: f(p, t, bus.ref),
        lambda f, p, s: f(p, s, t, bus.truth, bus.q_meas),
        lambda f, p, s: f(p, s, t, bus.q_meas, bus.truth, bus.obs),
        lambda f, p, s: f(p, s, t, bus.q_meas, bus.obs, bus.fb, bus.truth, bus.tf_hat),
        lambda f, p, s: f(p, s, t, bus.q_meas, bus.obs, bus.ref, bus.tf_hat, bus.tau_cmd, bus.fb_new, bus.sig),
        lambda f, p, s: f(p, s, t, bus.tau_cmd, bus.tau),
    )
    for k, (call, f, p, s) in enumerate(zip(calls, steps, params, states)):
        code = int(call(f, p, s))
        if code != 0:
            return k, code
    bus.fb[:] = bus.fb_new
    return -1, 0
