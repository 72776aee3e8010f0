"""Python to C for the model's formulas: ``dipcal_model.model``'s heading, dip and tilt
functions become the C header's (``dipcal export --to c``), so they are written once.

It reads a function's source (``ast``) and accepts only the small language those
functions are written in: float locals assigned once or updated (``h -= 360.0``),
``+ - * / %`` and unary minus, ``f[0]`` of an array parameter, ``math.sqrt``/``math.atan2``
(or a parameter defaulting to them), comparisons with ``and``/``or``, ``if`` (a ``raise``
in it returns NAN), ``return x`` or ``return a, b`` (C out-pointers), and
``a, b = g(...)`` of another function of the same module (inlined).  Anything else is
refused with the file, line and construct.  Parameters bound to constants are folded in
(``axis = (1.0, 0.0, 0.0)``: ``axis[1] * e1`` drops out) and locals nothing reads are
dropped, so the C reads like a hand-written one.

Example::

    from dipcal_model import model
    from dipcal.export import pyc
    text = pyc.c_function(model.dip_deg, "dipcal_dip_deg", arrays=("f", "b"),
                          names={"_RAD": "DIPCAL_RAD_TO_DEG"})
"""

import ast
import inspect
import math
import re
import textwrap

# math functions -> their single-precision C99 <math.h> names
C_MATH = {math.sqrt: "sqrtf", math.atan2: "atan2f", math.sin: "sinf", math.cos: "cosf",
          math.fabs: "fabsf"}

# Python's float % (the sign of the divisor; C's fmodf takes the dividend's)
MOD_HELPER = """/* Python's float %: the remainder takes the divisor's sign (fmodf's takes the dividend's). */
static inline float dipcal_mod(float x, float m)
{
    float r = fmodf(x, m);
    if (r != 0.0f && ((r < 0.0f) != (m < 0.0f)))
        r += m;
    return r;
}
"""

_PREC = {ast.Add: 12, ast.Sub: 12, ast.Mult: 13, ast.Div: 13}
_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_CMP = {ast.Eq: ("==", 9), ast.NotEq: ("!=", 9), ast.Lt: ("<", 10), ast.LtE: ("<=", 10),
        ast.Gt: (">", 10), ast.GtE: (">=", 10)}
_ATOM = 16
_IDENT = re.compile(r"[A-Za-z_][A-Za-z_0-9]*")


class TranslateError(ValueError):
    """A construct outside the language above (the message names the file and line)."""


class _Const:
    def __init__(self, value):
        self.value = value


class _C:
    def __init__(self, text, prec=_ATOM):
        self.text = text
        self.prec = prec


def _lit(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v in (math.inf, -math.inf):
        raise TranslateError("no C literal for %r" % (v,))
    return repr(float(v)) + "f"


def _as_c(x):
    if isinstance(x, _C):
        return x
    if isinstance(x.value, tuple):
        raise TranslateError("a tuple constant %r used as a number" % (x.value,))
    return _C(_lit(x.value), 14 if x.value < 0 else _ATOM)


def _paren(x, prec):
    x = _as_c(x)
    return "(%s)" % x.text if x.prec < prec else x.text


class _Function:
    """One Python function being turned into C statements (a callee inlined into it)."""

    def __init__(self, fn):
        self.fn = fn
        try:
            self.file = inspect.getsourcefile(fn) or "?"
            lines, self.first = inspect.getsourcelines(fn)
        except (OSError, TypeError) as e:
            raise TranslateError("%s: no source to translate (%s)" % (fn.__name__, e))
        tree = ast.parse(textwrap.dedent("".join(lines)))
        self.node = tree.body[0]
        if not isinstance(self.node, ast.FunctionDef):
            raise TranslateError("%s is not a plain function" % fn.__name__)

    def where(self, node):
        return "%s:%d" % (self.file, self.first + getattr(node, "lineno", 1) - 1)

    def refuse(self, node, what):
        raise TranslateError("%s: %s cannot be translated to C (%s): write it with the constructs "
                             "dipcal.export.pyc lists" % (self.where(node), what, self.fn.__name__))

    def params(self):
        a = self.node.args
        if a.vararg or a.kwarg or a.kwonlyargs or getattr(a, "posonlyargs", []):
            self.refuse(self.node, "*args, **kwargs or keyword-only parameters")
        names = [p.arg for p in a.args]
        defaults = self.fn.__defaults__ or ()
        return names, dict(zip(names[len(names) - len(defaults):], defaults))

    def body(self):
        stmts = list(self.node.body)
        if stmts and isinstance(stmts[0], ast.Expr) and isinstance(getattr(stmts[0], "value", None), ast.Constant) \
                and isinstance(stmts[0].value.value, str):
            stmts = stmts[1:]
        return stmts


class _Translator:
    def __init__(self, arrays, names, outs):
        self.arrays = tuple(arrays)
        self.names = dict(names or {})
        self.outs = tuple(outs or ())
        self.declared = set()
        self.uses_mod = False

    # -- expressions ------------------------------------------------------------------
    def expr(self, node, env, F):
        if isinstance(node, ast.Constant):
            if isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
                return _Const(node.value)
            F.refuse(node, "the constant %r" % (node.value,))
        if isinstance(node, ast.Name):
            return self.name(node, env, F)
        if isinstance(node, ast.Attribute):
            v = self.value_of(node, env, F)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                return _Const(v)
            F.refuse(node, "the attribute %s" % ast.unparse(node))
        if isinstance(node, ast.Subscript):
            base = node.value
            idx = node.slice
            if not (isinstance(base, ast.Name) and isinstance(idx, ast.Constant) and isinstance(idx.value, int)):
                F.refuse(node, "the subscript %s (only name[integer])" % ast.unparse(node))
            b = env.get(base.id)
            if isinstance(b, tuple) and b[0] == "array":
                if not 0 <= idx.value < 3:
                    F.refuse(node, "the index %d of a 3-vector" % idx.value)
                return _C("%s[%d]" % (b[1], idx.value))
            if isinstance(b, _Const) and isinstance(b.value, tuple):
                return _Const(float(b.value[idx.value]))
            F.refuse(node, "a subscript of %s (not an array parameter or a bound tuple)" % base.id)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            x = self.expr(node.operand, env, F)
            if isinstance(node.op, ast.UAdd):
                return x
            if isinstance(x, _Const):
                return _Const(-x.value)
            return _C("-" + _paren(x, 14), 14)
        if isinstance(node, ast.BinOp):
            return self.binop(node, env, F)
        if isinstance(node, ast.Call):
            fn = self.value_of(node.func, env, F)
            if fn not in C_MATH or node.keywords:
                F.refuse(node, "the call %s (only %s)" % (
                    ast.unparse(node.func), ", ".join(sorted("math." + f.__name__ for f in C_MATH))))
            args = [_as_c(self.expr(a, env, F)).text for a in node.args]
            return _C("%s(%s)" % (C_MATH[fn], ", ".join(args)))
        if isinstance(node, ast.Compare):
            if len(node.ops) != 1 or type(node.ops[0]) not in _CMP:
                F.refuse(node, "the comparison %s (one of == != < <= > >=)" % ast.unparse(node))
            op, prec = _CMP[type(node.ops[0])]
            left = self.expr(node.left, env, F)
            right = self.expr(node.comparators[0], env, F)
            return _C("%s %s %s" % (_paren(left, prec), op, _paren(right, prec + 1)), prec)
        if isinstance(node, ast.BoolOp):
            op, prec = ("&&", 5) if isinstance(node.op, ast.And) else ("||", 4)
            parts = []
            for v in node.values:
                x = _as_c(self.expr(v, env, F))
                # && inside || is parenthesised too (gcc -Wparentheses asks for it)
                parts.append("(%s)" % x.text if x.prec < prec or (x.prec in (4, 5) and x.prec != prec)
                             else x.text)
            return _C((" %s " % op).join(parts), prec)
        F.refuse(node, "the expression %s" % ast.unparse(node))

    def binop(self, node, env, F):
        left = self.expr(node.left, env, F)
        right = self.expr(node.right, env, F)
        op = type(node.op)
        if op is ast.Mod:
            self.uses_mod = True
            return _C("dipcal_mod(%s, %s)" % (_as_c(left).text, _as_c(right).text))
        if op not in _OPS:
            F.refuse(node, "the operator in %s (only + - * / %%)" % ast.unparse(node))
        lc = isinstance(left, _Const) and not isinstance(left.value, tuple)
        rc = isinstance(right, _Const) and not isinstance(right.value, tuple)
        # fold what a bound constant makes trivial (axis = (1, 0, 0)); 0 * x is taken as 0
        if lc and rc:
            return _Const({ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
                           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}[op](left.value, right.value))
        if op is ast.Mult:
            for c, x in ((left, right), (right, left)):
                if isinstance(c, _Const) and c.value == 0.0:
                    return _Const(0.0)
                if isinstance(c, _Const) and c.value == 1.0:
                    return x
        if op is ast.Add:
            if lc and left.value == 0.0:
                return right
            if rc and right.value == 0.0:
                return left
        if op is ast.Sub:
            if rc and right.value == 0.0:
                return left
            if lc and left.value == 0.0:
                return _C("-" + _paren(right, 14), 14)
        if op is ast.Div and rc and right.value == 1.0:
            return left
        prec = _PREC[op]
        return _C("%s %s %s" % (_paren(left, prec), _OPS[op], _paren(right, prec + 1)), prec)

    def name(self, node, env, F):
        if node.id in env:
            b = env[node.id]
            if isinstance(b, _Const):
                return b
            if isinstance(b, tuple) and b[0] == "var":
                return _C(b[1])
            if isinstance(b, tuple) and b[0] == "macro":
                return _C(b[1])
            F.refuse(node, "the name %s used as a number" % node.id)
        if node.id in self.names:
            return _C(self.names[node.id])
        v = F.fn.__globals__.get(node.id)
        if isinstance(v, float):
            return _Const(v)
        F.refuse(node, "the global name %s (give it in names=)" % node.id)

    def value_of(self, node, env, F):
        """The Python object a name or attribute stands for (math.sqrt, a bound function)."""
        if isinstance(node, ast.Name):
            b = env.get(node.id)
            if isinstance(b, tuple) and b[0] == "object":
                return b[1]
            if node.id in env:
                return None
            return F.fn.__globals__.get(node.id)
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            mod = F.fn.__globals__.get(node.value.id)
            if mod is math:
                return getattr(math, node.attr, None)
        return None

    # -- statements -------------------------------------------------------------------
    def bind_params(self, F, given):
        """env of F's parameters: ``given`` (inlined call) or the top function's bindings."""
        names, defaults = F.params()
        env = {}
        for p in names:
            if p in given:
                env[p] = given[p]
            elif p in defaults:
                env[p] = self.binding(defaults[p], F, p)
            else:
                F.refuse(F.node, "the parameter %s without a value (give it in arrays= or bind=)" % p)
        return env

    def binding(self, v, F, p):
        if callable(v):
            return ("object", v)
        if isinstance(v, str):
            return ("macro", v)
        if isinstance(v, tuple) and all(isinstance(x, (int, float)) for x in v):
            return _Const(tuple(float(x) for x in v))
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return _Const(float(v))
        F.refuse(F.node, "the parameter %s = %r" % (p, v))

    def block(self, stmts, env, F, out, top, depth=0):
        for st in stmts:
            if isinstance(st, ast.Assign):
                if len(st.targets) != 1:
                    F.refuse(st, "a chained assignment")
                tgt = st.targets[0]
                if isinstance(st.value, ast.Call) and self.is_model_function(st.value.func, env, F):
                    self.inline(st, tgt, env, F, out, depth)
                    continue
                if not isinstance(tgt, ast.Name):
                    F.refuse(st, "the assignment to %s" % ast.unparse(tgt))
                self.assign(tgt.id, self.expr(st.value, env, F), env, F, st, out, depth)
            elif isinstance(st, ast.AugAssign):
                if not isinstance(st.target, ast.Name) or type(st.op) not in _OPS:
                    F.refuse(st, "the update %s" % ast.unparse(st))
                b = env.get(st.target.id)
                if not (isinstance(b, tuple) and b[0] == "var"):
                    F.refuse(st, "an update of %s before it is set" % st.target.id)
                out.append(("aug", b[1], _OPS[type(st.op)], _as_c(self.expr(st.value, env, F)).text))
            elif isinstance(st, ast.If):
                cond = _as_c(self.expr(st.test, env, F)).text
                body, orelse = [], []
                self.block(st.body, env, F, body, top, depth + 1)
                self.block(st.orelse, env, F, orelse, top, depth + 1)
                out.append(("if", cond, body, orelse))
            elif isinstance(st, ast.Raise):
                if not top:
                    F.refuse(st, "a raise in an inlined function")
                out.append(("nan",))
            elif isinstance(st, ast.Return):
                if not top:
                    F.refuse(st, "a return inside an inlined function's body")
                self.ret(st, env, F, out)
            else:
                F.refuse(st, "the statement %s" % type(st).__name__)

    def assign(self, name, value, env, F, st, out, depth):
        b = env.get(name)
        if isinstance(b, tuple) and b[0] == "var":
            out.append(("set", b[1], _as_c(value).text))
            return
        if name in env:
            F.refuse(st, "an assignment to the parameter %s" % name)
        if depth:
            F.refuse(st, "%s first set inside an if (set it before)" % name)
        cname = name
        while cname in self.declared or cname in self.arrays or cname in self.outs:
            cname = cname + "_"
        self.declared.add(cname)
        env[name] = ("var", cname)
        out.append(("decl", cname, _as_c(value).text))

    def is_model_function(self, func, env, F):
        if not isinstance(func, ast.Name) or func.id in env:
            return False
        g = F.fn.__globals__.get(func.id)
        return inspect.isfunction(g) and g.__module__ == F.fn.__module__

    def inline(self, st, tgt, env, F, out, depth):
        call = st.value
        callee = _Function(F.fn.__globals__[call.func.id])
        if call.keywords:
            F.refuse(st, "keyword arguments to %s" % call.func.id)
        names, _ = callee.params()
        given = {}
        for p, a in zip(names, call.args):
            if isinstance(a, ast.Name) and a.id in env:
                given[p] = env[a.id]
            else:
                x = self.expr(a, env, F)
                if not isinstance(x, _Const):
                    F.refuse(a, "the argument %s (a name or a constant)" % ast.unparse(a))
                given[p] = x
        cenv = self.bind_params(callee, given)
        stmts = callee.body()
        if not stmts or not isinstance(stmts[-1], ast.Return) or stmts[-1].value is None:
            callee.refuse(callee.node, "a function to inline that does not end in one return")
        self.block(stmts[:-1], cenv, callee, out, False, depth)
        ret = stmts[-1].value
        targets = tgt.elts if isinstance(tgt, ast.Tuple) else [tgt]
        values = ret.elts if isinstance(ret, ast.Tuple) else [ret]
        if len(targets) != len(values) or not all(isinstance(t, ast.Name) for t in targets):
            F.refuse(st, "%s returns %d values for %d names" % (call.func.id, len(values), len(targets)))
        for t, v in zip(targets, values):
            self.assign(t.id, self.expr(v, cenv, callee), env, F, st, out, depth)

    def ret(self, st, env, F, out):
        v = st.value
        if self.outs:
            vals = v.elts if isinstance(v, ast.Tuple) else [v]
            if len(vals) != len(self.outs):
                F.refuse(st, "a return of %d values for the outs %s" % (len(vals), self.outs))
            for name, x in zip(self.outs, vals):
                out.append(("out", name, _as_c(self.expr(x, env, F)).text))
            out.append(("return", None))
        else:
            if v is None or isinstance(v, ast.Tuple):
                F.refuse(st, "a return of no value or of a tuple (give outs=)")
            out.append(("return", _as_c(self.expr(v, env, F)).text))


def _used(stmts, acc):
    for s in stmts:
        if s[0] in ("decl", "set", "aug", "out", "return"):
            acc.update(_IDENT.findall(s[-1] or ""))   # an update's own variable is not a read
        elif s[0] == "if":
            acc.update(_IDENT.findall(s[1]))
            _used(s[2], acc)
            _used(s[3], acc)
    return acc


def _drop_dead(stmts, live):
    out = []
    for s in stmts:
        if s[0] in ("decl", "set", "aug") and s[1] not in live:
            continue
        if s[0] == "if":
            s = ("if", s[1], _drop_dead(s[2], live), _drop_dead(s[3], live))
        out.append(s)
    return out


def _emit(stmts, indent, outs, ret_float):
    pad = "    " * indent
    lines = []
    for k, s in enumerate(stmts):
        kind = s[0]
        if kind == "decl":
            lines.append("%sfloat %s = %s;" % (pad, s[1], s[2]))
        elif kind == "set":
            lines.append("%s%s = %s;" % (pad, s[1], s[2]))
        elif kind == "aug":
            lines.append("%s%s %s= %s;" % (pad, s[1], s[2], s[3]))
        elif kind == "out":
            lines.append("%s*%s = %s;" % (pad, s[1], s[2]))
        elif kind == "return":
            if s[1] is not None:
                lines.append("%sreturn %s;" % (pad, s[1]))
            elif indent > 1 or k + 1 < len(stmts):
                lines.append("%sreturn;" % pad)
        elif kind == "nan":
            lines += ["%s*%s = NAN;" % (pad, o) for o in outs]
            lines.append("%sreturn%s;" % (pad, " NAN" if ret_float else ""))
        elif kind == "if":
            body = _emit(s[2], indent + 1, outs, ret_float)
            orelse = _emit(s[3], indent + 1, outs, ret_float)
            if len(body) == 1 and not orelse:
                lines += ["%sif (%s)" % (pad, s[1])] + body
            else:
                lines += ["%sif (%s) {" % (pad, s[1])] + body
                lines += (["%s} else {" % pad] + orelse if orelse else []) + ["%s}" % pad]
    return lines


def c_function(fn, name, arrays=(), bind=None, names=None, outs=None, comment=None):
    """The C99 text of ``fn`` as ``static inline`` function ``name``.

    ``arrays``: parameters that are ``const float x[3]`` in C; ``bind``: other parameters
    fixed (a tuple or number, folded in; a string, a C name such as a macro); parameters
    with defaults take them; ``names``: module globals -> C names; ``outs``: for a function
    returning a tuple, the names of its C out-pointers (the C function is then void).
    Returns (text, uses_mod): whether it calls ``dipcal_mod`` (``MOD_HELPER``)."""
    F = _Function(fn)
    tr = _Translator(arrays, names, outs)
    given = {a: ("array", a) for a in arrays}
    for k, v in (bind or {}).items():
        given[k] = tr.binding(v, F, k)
    env = tr.bind_params(F, given)
    stmts = []
    tr.block(F.body(), env, F, stmts, True)
    ret_float = not tr.outs
    while True:
        live = _used(stmts, set())
        slim = _drop_dead(stmts, live)
        if slim == stmts:
            break
        stmts = slim
    params = ["const float %s[3]" % a for a in arrays] + ["float *%s" % o for o in tr.outs]
    body = _emit(stmts, 1, tr.outs, ret_float)
    unused = [a for a in arrays if a not in live]
    body = ["    (void)%s;" % a for a in unused] + body
    doc = comment if comment is not None else (inspect.getdoc(fn) or "").split("\n\n")[0].replace("\n", " ")
    lines = textwrap.wrap(doc.replace("*/", "* /"), 88) + [
        "(dipcal_model.model.%s, translated by dipcal.export.pyc)" % fn.__name__]
    head = "/* " + "\n * ".join(lines) + " */\n"
    text = "%sstatic inline %s %s(%s)\n{\n%s\n}\n" % (
        head, "float" if ret_float else "void", name, ", ".join(params), "\n".join(body))
    return text, tr.uses_mod
