//! Forward-mode differentiation over a point's three-point stencil.
//!
//! The membrane energies (bending, wall repulsion) are sums of point terms, each a function of
//! the six coordinates q = [x_{k−1}, y_{k−1}, x_k, y_k, x_{k+1}, y_{k+1}]. Evaluating a term on
//! [`Dual`] numbers gives its value and its exact gradient ∂w/∂q in one pass, so the point
//! forces G = ∂W/∂X are the exact derivatives of the discrete energy. The wall profile of
//! `mesh` evaluates H(x) and H'(x) on the same numbers; both users reach this module from below.

/// A value with its derivatives with respect to the six coordinates of a point's stencil.
#[derive(Clone, Copy, Debug)]
pub struct Dual {
    pub v: f64,
    pub d: [f64; 6],
}

impl Dual {
    pub fn constant(v: f64) -> Dual {
        Dual { v, d: [0.0; 6] }
    }
    /// The coordinate q_i.
    pub fn variable(v: f64, i: usize) -> Dual {
        let mut d = [0.0; 6];
        d[i] = 1.0;
        Dual { v, d }
    }
    /// f(self) given f = `f` and f' = `df` at self.v (the chain rule).
    pub fn map(self, f: f64, df: f64) -> Dual {
        Dual { v: f, d: self.d.map(|x| df * x) }
    }
    pub fn sqrt(self) -> Dual {
        let s = self.v.sqrt();
        self.map(s, if s > 0.0 { 0.5 / s } else { 0.0 })
    }
    pub fn ln(self) -> Dual {
        self.map(self.v.ln(), 1.0 / self.v)
    }
    pub fn sin(self) -> Dual {
        self.map(self.v.sin(), self.v.cos())
    }
    pub fn cos(self) -> Dual {
        self.map(self.v.cos(), -self.v.sin())
    }
    pub fn scale(self, s: f64) -> Dual {
        Dual { v: s * self.v, d: self.d.map(|x| s * x) }
    }
}

impl std::ops::Add for Dual {
    type Output = Dual;
    fn add(self, o: Dual) -> Dual {
        let mut d = self.d;
        for (a, b) in d.iter_mut().zip(o.d) {
            *a += b;
        }
        Dual { v: self.v + o.v, d }
    }
}

impl std::ops::Sub for Dual {
    type Output = Dual;
    fn sub(self, o: Dual) -> Dual {
        self + (-o)
    }
}

impl std::ops::Neg for Dual {
    type Output = Dual;
    fn neg(self) -> Dual {
        self.scale(-1.0)
    }
}

impl std::ops::Mul for Dual {
    type Output = Dual;
    fn mul(self, o: Dual) -> Dual {
        let mut d = [0.0; 6];
        for (i, di) in d.iter_mut().enumerate() {
            *di = self.d[i] * o.v + self.v * o.d[i];
        }
        Dual { v: self.v * o.v, d }
    }
}

impl std::ops::Div for Dual {
    type Output = Dual;
    fn div(self, o: Dual) -> Dual {
        let mut d = [0.0; 6];
        for (i, di) in d.iter_mut().enumerate() {
            *di = (self.d[i] * o.v - self.v * o.d[i]) / (o.v * o.v);
        }
        Dual { v: self.v / o.v, d }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_rule_against_central_differences() {
        // w(q) = ln(q0) sin(q1) / sqrt(q2) + cos(q3 q4) − q5
        let f = |q: [Dual; 6]| q[0].ln() * q[1].sin() / q[2].sqrt() + (q[3] * q[4]).cos() - q[5];
        let x = [1.3, 0.4, 2.2, -0.7, 0.9, 5.0];
        let w = f(std::array::from_fn(|i| Dual::variable(x[i], i)));
        for i in 0..6 {
            let h = 1e-6;
            let at = |s: f64| {
                let mut q = x;
                q[i] += s;
                f(q.map(Dual::constant)).v
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!((w.d[i] - fd).abs() < 1e-8, "∂w/∂q{i}: {} vs {fd}", w.d[i]);
        }
    }
}
