"""Central finite differences, the independent reference of the gradient tests (float64)."""

import jax.numpy as jnp
import numpy as np

H = 1e-6
RTOL = 1e-5


def central_jacobian(f, x, h=H):
    """`d f / d x` by central differences, shape `f(x).shape + x.shape`; `h` a scalar or
    one step per entry of `x`."""
    x = np.asarray(x, dtype=np.float64)
    steps = np.broadcast_to(np.asarray(h, dtype=np.float64), x.shape)
    columns = []
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = steps.flat[i]
        e = e.reshape(x.shape)
        up, down = f(jnp.asarray(x + e)), f(jnp.asarray(x - e))
        columns.append((np.asarray(up) - np.asarray(down)) / (2 * steps.flat[i]))
    out = np.stack(columns, axis=-1)
    return out.reshape(out.shape[:-1] + x.shape)


def assert_derivative(J, fd, rtol=RTOL):
    """A derivative `J` equals the finite differences `fd`: same shape, finite, within
    `rtol`, and entries that should be zero within 1e-7 of the largest."""
    J, fd = np.asarray(J), np.asarray(fd)
    assert J.shape == fd.shape
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(J, fd, rtol=rtol, atol=1e-7 * np.abs(fd).max())
