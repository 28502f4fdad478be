"""A plain-loop transcription of FIELD.md, written independently of farmcoat's vectorised code.

Slow on purpose: one point, one vertex, one feather vertex at a time, exactly as the page reads.
The tests compare farmcoat against it to 1e-9.
"""

import math

import numpy as np


def normals(V, F):
    V = np.asarray(V, float)
    pos = {}
    weld = []
    for v in V:
        key = tuple(v + 0.0)
        weld.append(pos.setdefault(key, len(pos)))
    acc = np.zeros((len(pos), 3))
    for a, b, c in F:
        n = np.cross(V[b] - V[a], V[c] - V[a])
        for i in (a, b, c):
            acc[weld[i]] += n
    out = np.zeros((len(V), 3))
    for i in range(len(V)):
        n = acc[weld[i]]
        out[i] = n / math.sqrt(n @ n)
    return out


class Field:
    def __init__(self, V, N, T, n1, n2, k1, k2, b, K=10):
        self.V, self.N, self.T = (np.asarray(x, float) for x in (V, N, T))
        self.U = np.cross(self.T, self.N)
        self.n1, self.n2, self.k1, self.k2, self.b, self.K = n1, n2, k1, k2, b, K
        self.eps = 1e-7 * np.linalg.norm(self.V.max(0) - self.V.min(0))

    def near(self, p):
        d = [(math.sqrt(((p - v) ** 2).sum()), i) for i, v in enumerate(self.V)]
        d.sort()
        return [i for _, i in d[: self.K]]

    def FG(self, p):
        F = np.zeros(3)
        G = np.zeros(3)
        for i in self.near(p):
            d = max(math.sqrt(((p - self.V[i]) ** 2).sum()), self.eps)
            dperp = (p - self.V[i]) @ self.N[i]
            a = self.n1 * (1 - dperp / self.n2)
            F += a * self.N[i] / d**self.k1 + self.T[i] / d**self.k2
            G += self.b * a * self.N[i] / d**self.k1 + self.U[i] / d**self.k2
        return F, G

    def frame(self, p):
        F, G = self.FG(p)
        f = F / np.linalg.norm(F)
        gp = G - (G @ f) * f
        if np.linalg.norm(gp) <= 1e-9 * np.linalg.norm(G):
            n0 = self.near(p)[0]
            up = self.U[n0] - (self.U[n0] @ f) * f
            if np.linalg.norm(up) <= 1e-9 * np.linalg.norm(self.U[n0]):
                up = np.cross(self.N[n0], f)
            gp = up
        g = gp / np.linalg.norm(gp)
        return np.array([g, f, np.cross(g, f)])

    def trace(self, start, step, count):
        p = np.array(start, float)
        out = []
        for _ in range(count):
            out.append(p.copy())
            F, _ = self.FG(p)
            p = p + step * F / np.linalg.norm(F)
        return np.array(out)


def template_layers(tv, faces):
    edges = set()
    for f in faces:
        for i in range(len(f)):
            a, b = int(f[i]), int(f[(i + 1) % len(f)])
            if a != b:
                edges.add((min(a, b), max(a, b)))
    nbr = {i: set() for i in range(len(tv))}
    for a, b in edges:
        nbr[a].add(b)
        nbr[b].add(a)
    base = min(range(len(tv)), key=lambda i: (tv[i][1], i))
    layer = {base: 0}
    current = [base]
    while current:
        nxt = []
        for j in range(len(tv)):
            if j not in layer and any(k in current for k in nbr[j]):
                nxt.append(j)
        for j in nxt:
            layer[j] = layer[current[0]] + 1
        current = nxt
    return base, layer, nbr


def deform(field, tv, faces, roots, s_all, rigid=False):
    tv = np.asarray(tv, float)
    base, layer, nbr = template_layers(tv, faces)
    out = []
    for w in roots:
        s = s_all[w] if np.ndim(s_all) else s_all
        R = np.array([field.U[w], field.T[w], field.N[w]])
        P = {}
        if rigid:
            out.append([field.V[w] + s * tv[j] @ R for j in range(len(tv))])
            continue
        P[base] = field.V[w] + s * tv[base] @ R
        for depth in range(1, max(layer.values()) + 1):
            new = {}
            for j in range(len(tv)):
                if layer[j] != depth:
                    continue
                preds = []
                for k in sorted(nbr[j]):
                    if layer[k] < depth:
                        preds.append(P[k] + s * (tv[j] - tv[k]) @ field.frame(P[k]))
                new[j] = sum(preds) / len(preds)
            P.update(new)
        out.append([P[j] for j in range(len(tv))])
    return np.array(out)
