"""A small URScript interpreter: the subset that cell programs and the scripts sent to ports 30001-30003 use.

``compile_program`` tokenizes and parses the text (a recursive-descent parser to tuples) and compiles the tree to
closures, checking every called function and its arguments before anything runs. ``Program.run(host)`` is a
generator the controller's 500 Hz clock advances: it yields once per 2 ms tick whenever the script waits (``sync``,
``sleep``, a motion in progress) and acts on the controller through the ``Host`` protocol.

Deliberate simplifications: ``/`` is always float division; lists and poses are values (``x[i] = v`` gives ``x``
a modified copy); inside a function assignment makes a local unless the function declared the name ``global``,
and reads fall back to program-level variables; conditions and ``and``/``or``/``not`` take booleans only; ``+``
with a string joins the text of both sides; a blocking ``popup`` does not wait for the operator.
"""

import inspect
import math
import re
from collections.abc import Callable, Iterable, Iterator
from functools import partial
from typing import Any, Protocol

TICK_S = 0.002  # the controller's 500 Hz real-time loop
MAX_STEPS_PER_TICK = 100_000  # statements and loop tests without a wait before the 'infinite loop' error
MAX_CALL_DEPTH = 64
MAX_NESTING = 100  # brackets inside brackets
MAX_SOURCE_BYTES = 1 << 20  # a program file or a script sent to 30001-30003
MAX_TOKENS = 50_000  # a longer program is refused while it is read (ur_rtde's control script has ~6 000)


class ScriptError(Exception):
    """A compile or runtime error; its message is what the controller shows in its popup and log."""


class Host(Protocol):
    """The controller a running program acts through."""

    def move(self, kind: str, target: list[float], is_pose: bool, a: float, v: float, t: float, r: float) -> str:
        """Start a "movej" or "movel"; "" when the motion started, else the reason it did not."""

    def moving(self) -> bool:
        """Whether the last motion is still in progress."""

    def stop_motion(self) -> None:
        """Decelerate the arm to a stop (stopj, stopl)."""

    def register(self, kind: str, direction: str, index: int) -> float | int | bool:
        """An RTDE "int", "float" or "bool" register, "input" or "output"; ValueError for a bad index."""

    def write_register(self, kind: str, index: int, value: float | int | bool) -> None:
        """Set an output register; ValueError for a bad index."""

    def digital_out(self, n: int) -> bool:
        """A standard digital output."""

    def set_digital_out(self, n: int, value: bool) -> None:
        """Set a standard digital output."""

    def digital_in(self, n: int) -> bool:
        """A standard digital input."""

    def tool_digital_in(self, n: int) -> bool:
        """A tool digital input."""

    def analog_in(self, where: str, n: int) -> float:
        """A "standard" or "tool" analog input (V)."""

    def message(self, text: str, kind: str) -> None:
        """Log (kind "textmsg") or show (kind "popup") a message."""

    def pose(self, which: str) -> list[float]:
        """"actual_tcp" or "target_tcp" (a pose vector), "actual_q" or "target_q" (joint positions)."""

    def watchdog(self, variable: str, min_frequency: float, action: str) -> None:
        """Arm the RTDE watchdog on an input variable; action is "ignore", "pause" or "stop"."""


class Pose:
    """A URScript pose ``p[x, y, z, rx, ry, rz]``: never equal to a list of the same numbers."""

    __slots__ = ("values",)
    __hash__ = None

    def __init__(self, values: Iterable[float]) -> None:
        self.values = [float(v) for v in values]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Pose) and self.values == other.values

    def __repr__(self) -> str:
        return format_value(self)


def format_value(value: Any) -> str:
    """``value`` as URScript prints it (textmsg, to_str)."""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, Pose):
        return "p" + format_value(value.values)
    if isinstance(value, list):
        return "[" + ", ".join(map(format_value, value)) + "]"
    return str(value)


class _FaultError(Exception):
    """A runtime fault; the statement it happens in adds its line."""


class _Halt(Exception):  # noqa: N818 (halt() is an outcome, not an error)
    """halt(): the program ends normally."""


_FAULTS = (_FaultError, ValueError, TypeError, ArithmeticError)  # ValueError also from the host
_Node = tuple[Any, ...]  # ("kind", ...) trees from the parser
_Fn = Callable[["_Frame"], Any]  # a compiled expression or statement; a generator function when it blocks
_Compiled = tuple[_Fn, bool]  # (fn, blocks)


def _compile_error(line: int, message: str) -> ScriptError:
    return ScriptError(f"Compile error: line {line}: {message}")


def _type(value: Any) -> str:
    return {int: "int", float: "float", bool: "bool", str: "string", list: "list", Pose: "pose"}.get(
        type(value), "nothing")


def _num(value: Any) -> int | float:
    if type(value) in (int, float):  # not bool
        return value
    raise _FaultError(f"expected a number, got {_type(value)}")


def _typed(kind: type, what: str) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        if type(value) is not kind:
            raise _FaultError(f"expected {what}, got {_type(value)}")
        return value
    return check


_int, _bool, _str = _typed(int, "an int"), _typed(bool, "a bool"), _typed(str, "a string")


def _float(value: Any) -> float:
    return float(_num(value))


# ---------------------------------------------------------------------------------------------------- the tokenizer

_TOKEN = re.compile(r"""[ \t\r]+ | \#[^\n]* | (?P<nl>\n) | (?P<num>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)
    | "(?P<str>[^"\n]*)" | (?P<pose>\bp\[) | (?P<name>[A-Za-z_]\w*) | (?P<op>[=!<>]=|[-+*/%<>=()\[\],:])""", re.X)
_KEYWORDS = {"def", "sec", "end", "while", "if", "elif", "else", "return", "global", "local", "and", "or", "not"}
_Token = tuple[str, Any, int, str]  # kind, value, line, text


def _tokenize(text: str) -> list[_Token]:
    """Tokens; line ends inside brackets are dropped, so lists and calls may span lines."""
    tokens: list[_Token] = []
    line, depth, pos = 1, 0, 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            what = "unterminated string" if text[pos] == '"' else f"unexpected character {text[pos]!r}"
            raise _compile_error(line, what)
        pos, kind, word = m.end(), m.lastgroup, m.group()
        if kind == "nl":
            if depth == 0 and tokens and tokens[-1][0] != "nl":
                tokens.append(("nl", None, line, "end of line"))
            line += 1
        elif kind == "num":
            tokens.append(("const", float(word) if any(c in word for c in ".eE") else int(word), line, word))
        elif kind == "str":
            tokens.append(("const", m.group("str"), line, word))
        elif kind == "name" and word in ("True", "False"):
            tokens.append(("const", word == "True", line, word))
        elif kind == "name":
            tokens.append((word if word in _KEYWORDS else "name", word, line, word))
        elif kind is not None:  # an operator or p[
            depth = depth + 1 if word in ("(", "[", "p[") else max(depth - 1, 0) if word in (")", "]") else depth
            if depth > MAX_NESTING:
                raise _compile_error(line, f"brackets nest deeper than {MAX_NESTING}")
            tokens.append((word, None, line, word))
        if len(tokens) > MAX_TOKENS:
            raise _compile_error(line, f"the program is longer than {MAX_TOKENS} tokens")
    tokens.append(("eof", None, line, "end of file"))
    return tokens


# ------------------------------------------------------------------------------------------------------- the parser

_ENDS = ("nl", "eof", "end", "elif", "else")
_LEVELS = (("or",), ("and",), ("not",), ("==", "!=", "<", ">", "<=", ">="), ("+", "-"), ("*", "/", "%"))


class _Parser:
    """Recursive descent from tokens to ("kind", ...) tuples; statements carry their line as element 1."""

    def __init__(self, tokens: list[_Token]) -> None:
        self.tokens, self.pos = tokens, 0

    def peek(self, ahead: int = 0) -> _Token:
        return self.tokens[min(self.pos + ahead, len(self.tokens) - 1)]

    def take(self, kind: str | None = None) -> _Token:
        tok = self.peek()
        if kind is not None and tok[0] != kind:
            raise _compile_error(tok[2], f"expected '{kind}', found {self.describe(tok)}")
        self.pos += tok[0] != "eof"
        return tok

    @staticmethod
    def describe(tok: _Token) -> str:
        return tok[3] if tok[0] in ("nl", "eof") else f"'{tok[3]}'"

    def block(self, opener: _Token | None = None) -> list[_Node]:
        """The program (no opener), or the statements up to the next end/elif/else, which is left to the caller."""
        stmts = []
        while (kind := self.peek()[0]) not in (("eof",) if opener is None else ("end", "elif", "else")):
            if kind == "eof":
                raise _compile_error(opener[2], f"'{opener[3]}' has no matching 'end'")
            if kind == "nl":
                self.pos += 1
            else:
                stmts.append(self.statement())
        return stmts

    def statement(self) -> _Node:
        tok = self.peek()
        kind, line = tok[0], tok[2]
        if kind in ("def", "sec", "while", "if"):
            self.take()
            stmt = getattr(self, "compound_" + ("def" if kind == "sec" else kind))(tok)
        elif kind in ("global", "local"):
            self.take()
            name = self.take("name")[1]
            self.take("=")
            stmt = ("assign", line, kind, name, self.expr())
        elif kind == "return":
            self.take()
            stmt = ("return", line, None if self.peek()[0] in _ENDS else self.expr())
        elif kind == "name" and tok[1] == "halt" and self.peek(1)[0] in _ENDS:  # the bare keyword form
            self.take()
            stmt = ("expr", line, ("call", "halt", [], [], line))
        else:
            target = self.expr()
            if self.peek()[0] == "=":
                self.take()
                value = self.expr()
                if target[0] == "var":
                    stmt = ("assign", line, None, target[1], value)
                elif target[0] == "index" and target[1][0] == "var":
                    stmt = ("setitem", line, target[1][1], target[2], value)
                else:
                    raise _compile_error(line, "cannot assign to this expression")
            elif target[0] == "call":
                stmt = ("expr", line, target)
            else:
                raise _compile_error(line, "expected a statement")
        if self.peek()[0] not in _ENDS:
            raise _compile_error(self.peek()[2], f"expected end of line, found {self.describe(self.peek())}")
        return stmt

    def compound_def(self, tok: _Token) -> _Node:
        name = self.take("name")[1]
        self.take("(")
        params = []
        while self.peek()[0] != ")":
            params.append(self.take("name")[1])
            if self.peek()[0] != ")":
                self.take(",")
        self.take(")")
        self.take(":")
        body = self.block(tok)
        self.take("end")
        return "def", tok[2], name, params, body

    def compound_while(self, tok: _Token) -> _Node:
        cond = self.expr()
        self.take(":")
        body = self.block(tok)
        self.take("end")
        return "while", tok[2], cond, body

    def compound_if(self, tok: _Token) -> _Node:
        branches, orelse = [], []
        while True:
            cond = self.expr()
            self.take(":")
            branches.append((cond, self.block(tok)))
            kind = self.take()[0]  # end, elif or else
            if kind == "else":
                self.take(":")
                orelse = self.block(tok)
                self.take("end")
            if kind != "elif":
                return "if", tok[2], branches, orelse

    def expr(self, level: int = 0) -> _Node:
        if level == len(_LEVELS):
            return self.unary()
        ops = _LEVELS[level]
        if ops == ("not",):
            if self.peek()[0] == "not":
                self.take()
                return "not", self.expr(level)
            return self.expr(level + 1)
        node = self.expr(level + 1)
        while self.peek()[0] in ops:
            node = ("bin", self.take()[0], node, self.expr(level + 1))
        return node

    def unary(self) -> _Node:
        if self.peek()[0] == "-":
            self.take()
            return "neg", self.unary()
        node = self.atom()
        while self.peek()[0] == "[":
            self.take()
            node = ("index", node, self.expr())
            self.take("]")
        return node

    def atom(self) -> _Node:
        tok = self.take()
        kind = tok[0]
        if kind == "const":
            return "const", tok[1]
        if kind == "(":
            node = self.expr()
            self.take(")")
            return node
        if kind in ("[", "p["):
            items = []
            while self.peek()[0] != "]":
                items.append(self.expr())
                if self.peek()[0] != "]":
                    self.take(",")
            self.take("]")
            if kind == "[":
                return "list", items
            if len(items) != 6:
                raise _compile_error(tok[2], f"a pose has 6 elements, not {len(items)}")
            return "pose", items
        if kind == "name" and self.peek()[0] == "(":
            self.take()
            return self.call(tok)
        if kind == "name":
            return "var", tok[1]
        raise _compile_error(tok[2], f"unexpected {self.describe(tok)}")

    def call(self, tok: _Token) -> _Node:
        args, kwargs = [], []
        while self.peek()[0] != ")":
            if self.peek()[0] == "name" and self.peek(1)[0] == "=":
                key = self.take()[1]
                self.take("=")
                kwargs.append((key, self.expr()))
            elif kwargs:
                raise _compile_error(tok[2], f"{tok[1]}(): positional argument after a keyword argument")
            else:
                args.append(self.expr())
            if self.peek()[0] != ")":
                self.take(",")
        self.take(")")
        return "call", tok[1], args, kwargs, tok[2]


# ---------------------------------------------------------------------------------------------------- the evaluator

class _Run:
    """The state of one run of a program."""

    __slots__ = ("depth", "globals", "host", "line", "steps")

    def __init__(self, host: Host) -> None:
        self.host, self.globals, self.steps, self.depth, self.line = host, {}, 0, 0, 0

    def step(self) -> None:
        self.steps += 1
        if self.steps > MAX_STEPS_PER_TICK:
            raise _FaultError(f"infinite loop detected: more than {MAX_STEPS_PER_TICK} steps without a wait (sync())")


class _Frame:
    """A function's variables (at program level, the program's) and the program-level ones."""

    __slots__ = ("glob", "run", "vars")

    def __init__(self, run: _Run, variables: dict[str, Any], glob: dict[str, Any]) -> None:
        self.run, self.vars, self.glob = run, variables, glob


def _wait(run: _Run) -> Iterator[None]:
    """One controller tick."""
    yield
    run.steps = 0


def _as_gen(fn: _Fn, blocks: bool) -> _Fn:
    if blocks:
        return fn

    def gen(f: _Frame) -> Iterator[None]:
        yield from ()
        return fn(f)
    return gen


def _apply(op: Callable[..., Any], kids: list[_Compiled], blocking: bool = False) -> _Compiled:
    """``op`` of the kids' values, in order; ``blocking``: op returns a generator to run."""
    if any(blocks for _, blocks in kids):
        gens = [_as_gen(fn, blocks) for fn, blocks in kids]

        def run(f: _Frame) -> Iterator[None]:
            values = []
            for gen in gens:
                values.append((yield from gen(f)))
            return (yield from op(*values)) if blocking else op(*values)
        return run, True
    fns = [fn for fn, _ in kids]
    if len(fns) == 1:
        (a,) = fns
        return (lambda f: op(a(f))), blocking
    if len(fns) == 2:
        a, b = fns
        return (lambda f: op(a(f), b(f))), blocking
    return (lambda f: op(*[fn(f) for fn in fns])), blocking


_RUN: _Compiled = (lambda f: f.run), False
_FRAME: _Compiled = (lambda f: f), False


def _truth(value: Any) -> bool:
    if type(value) is bool:
        return value
    raise _FaultError(f"expected a bool, got {_type(value)}")


def _arithmetic(symbol: str, fn: Callable[[Any, Any], Any]) -> Callable[[Any, Any], Any]:
    def op(a: Any, b: Any) -> Any:
        if type(a) in (int, float) and type(b) in (int, float):
            return fn(a, b)
        if symbol == "+" and str in (type(a), type(b)):
            return format_value(a) + format_value(b)
        raise _FaultError(f"cannot apply '{symbol}' to {_type(a)} and {_type(b)}")
    return op


_BINARY = {symbol: _arithmetic(symbol, fn) for symbol, fn in (
    ("+", lambda a, b: a + b), ("-", lambda a, b: a - b), ("*", lambda a, b: a * b), ("/", lambda a, b: a / b),
    ("%", lambda a, b: a % b), ("<", lambda a, b: a < b), (">", lambda a, b: a > b), ("<=", lambda a, b: a <= b),
    (">=", lambda a, b: a >= b))}
_BINARY |= {"==": lambda a, b: a == b, "!=": lambda a, b: a != b}


def _neg(value: Any) -> int | float:
    return -_num(value)


def _index(container: Any, i: Any) -> Any:
    items = container.values if isinstance(container, Pose) else container
    if type(items) is not list:
        raise _FaultError(f"cannot index {_type(container)}")
    if type(i) is not int or not 0 <= i < len(items):
        raise _FaultError(f"index {format_value(i)} out of range for {_type(container)} of length {len(items)}")
    return items[i]


def _setitem(container: Any, i: Any, value: Any) -> Any:
    """A copy of the list or pose with element i replaced."""
    _index(container, i)
    if isinstance(container, Pose):
        values = list(container.values)
        values[i] = _num(value)
        return Pose(values)
    return [value if k == i else v for k, v in enumerate(container)]


_MISSING = object()


def _variable(name: str) -> _Fn:
    def read(f: _Frame) -> Any:
        value = f.vars.get(name, _MISSING)
        if value is _MISSING:
            value = f.glob.get(name, _MISSING)
            if value is _MISSING:
                raise _FaultError(f"variable '{name}' is not defined")
        return value
    return read


class _Function:
    """A user-defined function; its body is compiled after every function is known."""

    def __init__(self, params: list[str]) -> None:
        self.params, self.body = params, None


def _invoke(function: _Function, run: _Run, *args: Any) -> Iterator[None]:
    if run.depth >= MAX_CALL_DEPTH:
        raise _FaultError(f"more than {MAX_CALL_DEPTH} nested function calls")
    run.depth += 1
    try:
        result = yield from function.body(_Frame(run, dict(zip(function.params, args, strict=True)), run.globals))
    finally:
        run.depth -= 1
    return result[0] if result else None


def _discard(_value: Any) -> None:
    return None


class _Compiler:
    """AST to closures. A block returns None, or (value,) when a ``return`` ran."""

    def __init__(self, functions: dict[str, _Function]) -> None:
        self.functions = functions
        self.declared: set[str] | None = None  # names the function being compiled declared global

    def function(self, stmts: list[_Node]) -> _Fn:
        self.declared = set()
        body = self.block(stmts)
        self.declared = None
        return body

    def block(self, stmts: list[_Node]) -> _Fn:
        items = [(stmt[1], *self.statement(stmt)) for stmt in stmts]

        def run(f: _Frame) -> Iterator[None]:
            for line, fn, blocks in items:
                try:
                    f.run.step()
                    f.run.line = line
                    result = (yield from fn(f)) if blocks else fn(f)
                except _FAULTS as e:
                    raise ScriptError(f"Runtime error: line {line}: {e}") from None
                if result is not None:
                    return result
            return None
        return run

    def statement(self, stmt: _Node) -> _Compiled:
        kind = stmt[0]
        if kind == "assign":
            _, _, scope, name, value = stmt
            if scope == "global" and self.declared is not None:
                self.declared.add(name)
            to_globals = scope == "global" or (scope is None and self.declared is not None and name in self.declared)

            def assign(f: _Frame, value: Any) -> None:
                (f.glob if to_globals else f.vars)[name] = value
            return _apply(assign, [_FRAME, self.expr(value)])
        if kind == "setitem":
            _, _, name, index, value = stmt
            read = _variable(name)

            def setitem(f: _Frame, i: Any, value: Any) -> None:
                new = _setitem(read(f), i, value)
                (f.vars if name in f.vars else f.glob)[name] = new
            return _apply(setitem, [_FRAME, self.expr(index), self.expr(value)])
        if kind == "return":
            if stmt[2] is None:
                return (lambda f: (None,)), False
            return _apply(lambda value: (value,), [self.expr(stmt[2])])
        if kind == "expr":
            return _apply(_discard, [self.expr(stmt[2])])
        if kind == "while":
            return self.loop(self.expr(stmt[2]), self.block(stmt[3])), True
        if kind == "if":
            branches = [(self.expr(cond), self.block(body)) for cond, body in stmt[2]]
            return self.branch(branches, self.block(stmt[3])), True
        raise _compile_error(stmt[1], "functions can only be defined at program level")

    @staticmethod
    def loop(cond: _Compiled, body: _Fn) -> _Fn:
        test, blocks = cond

        def run(f: _Frame) -> Iterator[None]:
            while _truth((yield from test(f)) if blocks else test(f)):
                result = yield from body(f)
                if result is not None:
                    return result
                f.run.step()
            return None
        return run

    @staticmethod
    def branch(branches: list[tuple[_Compiled, _Fn]], orelse: _Fn) -> _Fn:
        def run(f: _Frame) -> Iterator[None]:
            for (test, blocks), body in branches:
                if _truth((yield from test(f)) if blocks else test(f)):
                    return (yield from body(f))
            return (yield from orelse(f))
        return run

    def expr(self, node: _Node) -> _Compiled:
        kind = node[0]
        if kind == "const":
            value = node[1]
            return (lambda f: value), False
        if kind == "var":
            return _variable(node[1]), False
        if kind == "call":
            return self.call(*node[1:])
        if kind == "bin" and node[1] in ("and", "or"):
            return self.logic(node[1] == "or", self.expr(node[2]), self.expr(node[3]))
        if kind == "bin":
            return _apply(_BINARY[node[1]], [self.expr(node[2]), self.expr(node[3])])
        kids = [self.expr(n) for n in (node[1] if kind in ("list", "pose") else node[1:])]
        op = {"list": lambda *items: list(items), "pose": lambda *items: Pose(map(_num, items)),
              "neg": _neg, "not": lambda value: not _truth(value), "index": _index}[kind]
        return _apply(op, kids)

    @staticmethod
    def logic(is_or: bool, left: _Compiled, right: _Compiled) -> _Compiled:
        """``and`` / ``or``, short-circuit: ``is_or`` is also the left value that decides alone."""
        (a, a_blocks), (b, b_blocks) = left, right
        if not (a_blocks or b_blocks):
            return (lambda f: is_or if _truth(a(f)) == is_or else _truth(b(f))), False
        ga, gb = _as_gen(a, a_blocks), _as_gen(b, b_blocks)

        def run(f: _Frame) -> Iterator[None]:
            if _truth((yield from ga(f))) == is_or:
                return is_or
            return _truth((yield from gb(f)))
        return run, True

    def call(self, name: str, args: list[_Node], kwargs: list[tuple[str, _Node]], line: int) -> _Compiled:
        function = self.functions.get(name)
        if function is not None:
            impl, params, defaults, blocking = partial(_invoke, function), function.params, {}, True
        elif name in _BUILTINS:
            impl, params, defaults, blocking = _BUILTINS[name]
        else:
            raise _compile_error(line, f"unknown function '{name}'")
        if len(args) > len(params):
            raise _compile_error(line, f"{name}() takes {len(params)} arguments, got {len(args)}")
        bound = dict(zip(params, args, strict=False))
        for key, value in kwargs:
            if key not in params or key in bound:
                raise _compile_error(line, f"{name}() got an unexpected or repeated argument '{key}'")
            bound[key] = value
        for param in params:
            if param not in bound:
                if param not in defaults:
                    raise _compile_error(line, f"{name}() is missing argument '{param}'")
                bound[param] = ("const", defaults[param])
        return _apply(impl, [_RUN, *(self.expr(bound[p]) for p in params)], blocking)


# ----------------------------------------------------------------------------------------------------- the built-ins

_BUILTINS: dict[str, tuple[Callable[..., Any], list[str], dict[str, Any], bool]] = {}


def _builtin(name: str, impl: Callable[..., Any], blocking: bool = False) -> None:
    """Register impl(run, *args), its parameters and defaults, as ``name``; a blocking impl returns a generator."""
    params = list(inspect.signature(impl).parameters.values())[1:]
    defaults = {p.name: p.default for p in params if p.default is not p.empty}
    _BUILTINS[name] = impl, [p.name for p in params], defaults, blocking


def _move(run: _Run, kind: str, target: Any, a: Any, v: Any, t: Any, r: Any) -> Iterator[None]:
    is_pose = isinstance(target, Pose)
    values = target.values if is_pose else target
    if type(values) is not list or len(values) != 6:
        raise _FaultError(f"{kind} needs a pose or 6 joint positions, got {_type(target)}")
    reason = run.host.move(kind, [_float(x) for x in values], is_pose, _float(a), _float(v), _float(t), _float(r))
    if reason:
        raise _FaultError(reason)
    yield from _wait(run)
    yield from _until_stopped(run)


def _stop(run: _Run, a: Any) -> Iterator[None]:
    _num(a)
    run.host.stop_motion()
    yield from _until_stopped(run)


def _until_stopped(run: _Run) -> Iterator[None]:
    while run.host.moving():
        yield from _wait(run)


def _sleep(run: _Run, t: Any) -> Iterator[None]:
    if _num(t) < 0:
        raise _FaultError("sleep() needs a time >= 0")
    for _ in range(max(math.ceil(t / TICK_S - 1e-9), 1) if t > 0 else 0):
        yield from _wait(run)


def _halt(run: _Run) -> None:
    raise _Halt


def _watchdog(run: _Run, variable_name: Any, min_frequency: Any, action: Any = "pause") -> None:
    action = _str(action).lower()
    if action not in ("ignore", "pause", "stop"):
        raise _FaultError(f"rtde_set_watchdog(): action must be IGNORE, PAUSE or STOP, not {action.upper()}")
    run.host.watchdog(_str(variable_name), _float(min_frequency), action)


def _norm(run: _Run, a: Any) -> float:
    if isinstance(a, Pose | list):
        return math.hypot(*map(_num, a.values if isinstance(a, Pose) else a))
    return math.fabs(_num(a))


def _length(run: _Run, v: Any) -> int:
    if not isinstance(v, str | list | Pose):
        raise _FaultError(f"length() of {_type(v)}")
    return len(v.values if isinstance(v, Pose) else v)


def _registers(word: str, kind: str, check: Callable[[Any], Any]) -> None:
    _builtin(f"read_input_{word}_register", lambda run, n: run.host.register(kind, "input", _int(n)))
    _builtin(f"read_output_{word}_register", lambda run, n: run.host.register(kind, "output", _int(n)))
    _builtin(f"write_output_{word}_register",
             lambda run, n, value: run.host.write_register(kind, _int(n), check(value)))


def _state(name: str, which: str, wrap: Callable[[list[float]], Any]) -> None:
    _builtin(name, lambda run: wrap(run.host.pose(which)))


def _math(name: str, fn: Callable[[float], Any]) -> None:
    _builtin(name, lambda run, x: fn(_num(x)))


_builtin("movej", lambda run, q, a=1.4, v=1.05, t=0, r=0: _move(run, "movej", q, a, v, t, r), blocking=True)
_builtin("movel", lambda run, pose, a=1.2, v=0.25, t=0, r=0: _move(run, "movel", pose, a, v, t, r), blocking=True)
_builtin("stopj", _stop, blocking=True)
_builtin("stopl", _stop, blocking=True)
_builtin("sleep", _sleep, blocking=True)
_builtin("sync", _wait, blocking=True)
_builtin("halt", _halt)
_builtin("set_standard_digital_out", lambda run, n, b: run.host.set_digital_out(_int(n), _bool(b)))
_builtin("get_standard_digital_out", lambda run, n: run.host.digital_out(_int(n)))
_builtin("get_standard_digital_in", lambda run, n: run.host.digital_in(_int(n)))
_builtin("get_tool_digital_in", lambda run, n: run.host.tool_digital_in(_int(n)))
_builtin("get_standard_analog_in", lambda run, n: run.host.analog_in("standard", _int(n)))
_builtin("get_tool_analog_in", lambda run, n: run.host.analog_in("tool", _int(n)))
_registers("integer", "int", _int)
_registers("float", "float", _float)
_registers("boolean", "bool", _bool)
_builtin("textmsg", lambda run, a, b="": run.host.message(format_value(a) + format_value(b), "textmsg"))
_builtin("popup", lambda run, s, title="Popup", warning=False, error=False, blocking=False:  # shown, never waited on
         run.host.message(format_value(s), "popup"))
_state("get_actual_tcp_pose", "actual_tcp", Pose)
_state("get_target_tcp_pose", "target_tcp", Pose)
_state("get_actual_joint_positions", "actual_q", list)
_state("get_target_joint_positions", "target_q", list)
_builtin("rtde_set_watchdog", _watchdog)
for _name, _fn in (("sqrt", math.sqrt), ("sin", math.sin), ("cos", math.cos), ("tan", math.tan), ("acos", math.acos),
                   ("asin", math.asin), ("fabs", math.fabs), ("floor", math.floor), ("ceil", math.ceil),
                   ("d2r", math.radians), ("r2d", math.degrees), ("is_nan", math.isnan)):
    _math(_name, _fn)
_builtin("atan2", lambda run, y, x: math.atan2(_num(y), _num(x)))
_builtin("pow", lambda run, base, exponent: math.pow(_num(base), _num(exponent)))
_builtin("norm", _norm)
_builtin("length", _length)
_builtin("to_str", lambda run, value: format_value(value))
_builtin("str", lambda run, value: format_value(value))
_builtin("str_cat", lambda run, a, b: format_value(a) + format_value(b))


# ------------------------------------------------------------------------------------------------------ the program

class Program:
    """A compiled URScript program."""

    def __init__(self, name: str, body: _Fn) -> None:
        self.name = name
        self._body = body
        self._run: _Run | None = None

    @property
    def line(self) -> int:
        """The line of the statement the latest run executes (0 before it starts)."""
        return self._run.line if self._run is not None else 0

    def run(self, host: Host) -> Iterator[None]:
        """Execute the program, yielding once per 2 ms tick while it waits (sync, sleep, a motion in progress).

        Raises ScriptError('Runtime error: line N: ...') on a fault, including more than MAX_STEPS_PER_TICK steps
        without a wait; returns when the program ends or calls halt().
        """
        run = self._run = _Run(host)
        try:
            yield from self._body(_Frame(run, run.globals, run.globals))
        except _Halt:
            return
        except RecursionError:
            raise ScriptError("Runtime error: the program nests too deeply") from None


def compile_program(text: str, name: str = "") -> Program:
    """Parse and check a URScript program.

    ``text`` is one top-level ``def name(): ... end`` (or ``sec``: the program, named by it) or bare statements
    (the program ``name`` or 'unnamed'). ScriptError('Compile error: line N: ...') on a syntax error or a call to
    an unknown function or with wrong arguments.
    """
    try:
        stmts = _Parser(_tokenize(text)).block()
        if len(stmts) == 1 and stmts[0][0] == "def":
            _, _, name, _, stmts = stmts[0]
        functions: dict[str, _Function] = {}
        for stmt in stmts:
            if stmt[0] == "def":
                if stmt[2] in functions:
                    raise _compile_error(stmt[1], f"function '{stmt[2]}' is defined twice")
                functions[stmt[2]] = _Function(stmt[3])
        compiler = _Compiler(functions)
        for stmt in stmts:
            if stmt[0] == "def":
                functions[stmt[2]].body = compiler.function(stmt[4])
        return Program(name or "unnamed", compiler.block([stmt for stmt in stmts if stmt[0] != "def"]))
    except RecursionError:
        raise ScriptError("Compile error: the program nests too deeply") from None
