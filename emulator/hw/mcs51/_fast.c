/* The MCS-51 core's fast loop in C: the same loop as Mcs51.run's inner `while` in core.py,
 * instruction for instruction.
 *
 * core.py stays the reference (INSFIL_PURE=1 selects it, and it is used where this module is
 * not built). This loop executes, natively, an instruction whose table entry prog[pc] is the
 * generic handler of its opcode (ops.py); any other entry (a wait-loop handler, a
 * breakpoint's trap, a fault handler) is called as the Python loop calls it. Every SFR with
 * side effects is reached through the same Python readers and writers the handlers use
 * (srd/swr), except three whose effects are plain byte operations: PSW's parity on read,
 * the ports' reads (latch, or latch AND pins), and a port write whose changed bits neither
 * raise a pin event nor are watched by the board (the Python writer would only store it).
 * Before every call into Python T[0] is the executing instruction's start and after it the
 * horizon H[0] is read again, as the Python loop reads it before every instruction.
 *
 * Instruction semantics: ops.py, whose table this file follows case by case (the same reads
 * and writes in the same order); tests/test_mcs51_fast.py runs both on the same programs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>


typedef struct {
    PyObject_HEAD
    PyObject *code, *ram, *sfr, *xram, *ext, *watch;   /* bytearrays */
    PyObject *handlers;                               /* list: opcode -> generic handler */
    PyObject *srd, *swr;                              /* lists of 256: None or callable */
    PyObject *T, *H, *sphw;                           /* one-element lists */
    PyObject *reti, *fault;                           /* callable; the _Fault class */
    int top;
    uint8_t cyc_of[256];                              /* machine cycles per opcode: ops.CYCLES */
    /* per run */
    uint8_t *c, *r, *s, *x, *ex, *wa;
    Py_ssize_t xsize;
    long long cyc, h;
    long sphw_v;
    int cb;
    /* where the last run stopped (pc, cycle, instructions), also when it raised */
    long long last_pc, last_cyc, last_k;
} Fast;

#define PSW 0xD0
#define ACC 0xE0
#define B_ 0xF0
#define SP 0x81
#define DPL 0x82
#define DPH 0x83
#define P2 0xA0

static int parity(int v) {
    v ^= v >> 4; v ^= v >> 2; v ^= v >> 1;
    return v & 1;
}

static int set_T(Fast *f) {
    PyObject *v = PyLong_FromLongLong(f->cyc);
    if (v == NULL) return -1;
    return PyList_SetItem(f->T, 0, v);   /* steals v */
}

static int reload_H(Fast *f) {
    long long h = PyLong_AsLongLong(PyList_GET_ITEM(f->H, 0));
    if (h == -1 && PyErr_Occurred()) return -1;
    f->h = h;
    return 0;
}

static int byte_of(PyObject *o) {
    if (o == NULL) return -1;
    long v = PyLong_AsLong(o);
    Py_DECREF(o);
    if (v == -1 && PyErr_Occurred()) return -1;
    if (v < 0 || v > 255) {
        PyErr_SetString(PyExc_ValueError, "byte must be in range(0, 256)");
        return -1;
    }
    return (int)v;
}

static int fault(Fast *f, const char *kind, const char *detail) {
    PyObject *e = PyObject_CallFunction(f->fault, "ss", kind, detail);
    if (e != NULL) {
        PyErr_SetObject((PyObject *)Py_TYPE(e), e);
        Py_DECREF(e);
    }
    return -1;
}

/* rd(a) / rdl(a): direct read; latch=1 is the read-modify-write read (ports give their latch) */
static int rd(Fast *f, int a, int latch) {
    if (a < 0x80) return f->r[a];
    if (a == PSW) return (f->s[PSW] & 0xFE) | parity(f->s[ACC]);
    if ((a & 0xCF) == 0x80) {                          /* P0 P1 P2 P3 */
        return latch ? f->s[a] : (f->s[a] & f->ex[(a >> 4) & 3]);
    }
    PyObject *fn = PyList_GET_ITEM(f->srd, a);
    if (fn == Py_None) return f->s[a];
    if (set_T(f) < 0) return -1;
    int v = byte_of(PyObject_CallOneArg(fn, latch ? Py_True : Py_False));
    if (v < 0 || reload_H(f) < 0) return -1;
    return v;
}

static int wr(Fast *f, int n, int a, int v) {
    if (a < 0x80) { f->r[a] = (uint8_t)v; return 0; }
    if ((a & 0xCF) == 0x80) {                          /* a port */
        int i = (a >> 4) & 3, old = f->s[a];
        if (old == v) return 0;
        int pins = i == 3 ? 0xFF : i == 1 ? 0x02 : 0;  /* pins that raise events */
        int mask = (f->ex[i] & pins) | (f->cb ? f->wa[i] : 0);
        if (!((old ^ v) & mask)) { f->s[a] = (uint8_t)v; return 0; }
    }
    PyObject *fn = PyList_GET_ITEM(f->swr, a);
    if (fn == Py_None) { f->s[a] = (uint8_t)v; return 0; }
    if (set_T(f) < 0) return -1;
    PyObject *args[2];
    args[0] = PyLong_FromLong(v);
    args[1] = PyLong_FromLong(n);
    PyObject *res = (args[0] && args[1]) ? PyObject_Vectorcall(fn, args, 2, NULL) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    if (res == NULL) return -1;
    Py_DECREF(res);
    return reload_H(f);
}

static int brd(Fast *f, int b, int latch) {
    if (b < 0x80) return (f->r[0x20 + (b >> 3)] >> (b & 7)) & 1;
    int v = rd(f, b & 0xF8, latch);
    return v < 0 ? -1 : (v >> (b & 7)) & 1;
}

static int bwr(Fast *f, int n, int b, int v) {
    int m = 1 << (b & 7);
    if (b < 0x80) {
        int a = 0x20 + (b >> 3);
        f->r[a] = (uint8_t)(v ? (f->r[a] | m) : (f->r[a] & ~m));
        return 0;
    }
    int a = b & 0xF8;
    int x = rd(f, a, 1);
    if (x < 0) return -1;
    return wr(f, n, a, v ? (x | m) : (x & ~m & 0xFF));
}

static int note_sp(Fast *f, int s) {
    if (s > f->sphw_v) {
        PyObject *o = PyLong_FromLong(s);
        if (o == NULL || PyList_SetItem(f->sphw, 0, o) < 0) return -1;
        f->sphw_v = s;
    }
    return 0;
}

static int push(Fast *f, int v) {
    int s = f->s[SP] + 1;
    if (s > f->top) {
        char d[80];
        snprintf(d, sizeof d, "PUSH with SP=0x%02X, stack_top=0x%02X", s - 1, f->top);
        return fault(f, "stack_overflow", d);
    }
    f->s[SP] = (uint8_t)s;
    f->r[s] = (uint8_t)v;
    return note_sp(f, s);
}

static int call(Fast *f, long long ret_addr) {
    int s = f->s[SP];
    if (s + 2 > f->top) {
        char d[80];
        snprintf(d, sizeof d, "call with SP=0x%02X, stack_top=0x%02X", s, f->top);
        return fault(f, "stack_overflow", d);
    }
    f->r[s + 1] = (uint8_t)(ret_addr & 0xFF);
    f->r[s + 2] = (uint8_t)((ret_addr >> 8) & 0xFF);
    f->s[SP] = (uint8_t)(s + 2);
    return note_sp(f, s + 2);
}

static int pop(Fast *f) {
    int s = f->s[SP];
    if (s < 1) return fault(f, "stack_underflow", "POP with SP=0x00");
    f->s[SP] = (uint8_t)(s - 1);
    return f->r[s];
}

static long long ret(Fast *f) {
    int s = f->s[SP];
    if (s < 2) {
        char d[80];
        snprintf(d, sizeof d, "return with SP=0x%02X", s);
        return fault(f, "stack_underflow", d);
    }
    f->s[SP] = (uint8_t)(s - 2);
    return ((long long)f->r[s] << 8) | f->r[s - 1];
}

static void alu(Fast *f, int kind, int v) {
    uint8_t *s = f->s;
    int a = s[ACC], r, p, c;
    switch (kind) {
    case 0x2:  /* ADD */
        r = a + v;
        p = s[PSW] & 0x3B;
        if (r > 0xFF) p |= 0x80;
        if ((a & 15) + (v & 15) > 15) p |= 0x40;
        if ((a ^ r) & (v ^ r) & 0x80) p |= 0x04;
        s[ACC] = (uint8_t)r; s[PSW] = (uint8_t)p;
        break;
    case 0x3:  /* ADDC */
        p = s[PSW]; c = p >> 7;
        r = a + v + c;
        p &= 0x3B;
        if (r > 0xFF) p |= 0x80;
        if ((a & 15) + (v & 15) + c > 15) p |= 0x40;
        if ((a ^ r) & (v ^ r) & 0x80) p |= 0x04;
        s[ACC] = (uint8_t)r; s[PSW] = (uint8_t)p;
        break;
    case 0x9:  /* SUBB */
        p = s[PSW]; c = p >> 7;
        r = a - v - c;
        p &= 0x3B;
        if (r < 0) p |= 0x80;
        if ((a & 15) - (v & 15) - c < 0) p |= 0x40;
        if ((a ^ v) & (a ^ r) & 0x80) p |= 0x04;
        s[ACC] = (uint8_t)r; s[PSW] = (uint8_t)p;
        break;
    case 0x4: s[ACC] = (uint8_t)(a | v); break;
    case 0x5: s[ACC] = (uint8_t)(a & v); break;
    case 0x6: s[ACC] = (uint8_t)(a ^ v); break;
    default:  s[ACC] = (uint8_t)v; break;  /* MOV */
    }
}

#define RN(n) ((s[PSW] & 0x18) | (n))
#define RI(i) (r[RN(i)])
#define REL2 ((pc + 2 + (int8_t)c[pc + 1]) & 0xFFFF)
#define REL3 ((pc + 3 + (int8_t)c[pc + 2]) & 0xFFFF)
#define TRY(x) do { if ((x) < 0) goto fail; } while (0)
#define GET(var, x) do { int _v = (x); if (_v < 0) goto fail; var = _v; } while (0)
#define SETC(cond) do { if (cond) s[PSW] |= 0x80; else s[PSW] &= 0x7F; } while (0)

static PyObject *Fast_run(Fast *f, PyObject *args) {
    PyObject *prog, *ncy;
    long long pc, cyc;
    int cb;
    if (!PyArg_ParseTuple(args, "O!O!LLp", &PyList_Type, &prog, &PyList_Type, &ncy, &pc, &cyc, &cb))
        return NULL;
    Py_ssize_t nprog = PyList_GET_SIZE(prog);
    if (PyList_GET_SIZE(ncy) != nprog || PyByteArray_GET_SIZE(f->code) < 0x10003) {
        PyErr_SetString(PyExc_ValueError, "prog/ncy/code sizes disagree");
        return NULL;
    }
    f->c = (uint8_t *)PyByteArray_AS_STRING(f->code);
    f->r = (uint8_t *)PyByteArray_AS_STRING(f->ram);
    f->s = (uint8_t *)PyByteArray_AS_STRING(f->sfr);
    f->x = (uint8_t *)PyByteArray_AS_STRING(f->xram);
    f->xsize = PyByteArray_GET_SIZE(f->xram);
    f->ex = (uint8_t *)PyByteArray_AS_STRING(f->ext);
    f->wa = (uint8_t *)PyByteArray_AS_STRING(f->watch);
    f->cb = cb;
    f->sphw_v = PyLong_AsLong(PyList_GET_ITEM(f->sphw, 0));
    if (f->sphw_v == -1 && PyErr_Occurred()) return NULL;
    long long k = 0, e, npc;
    const uint8_t *c = f->c;
    uint8_t *r = f->r, *s = f->s;
    int v, x, d, b, op;
    if (reload_H(f) < 0) goto fail;
    for (;;) {
        if (pc < 0 || pc >= nprog) {
            PyErr_Format(PyExc_IndexError, "pc %lld outside the program table", pc);
            goto fail;
        }
        PyObject *h = PyList_GET_ITEM(prog, pc);
        op = pc < 0x10000 ? c[pc] : -1;
        if (op < 0 || h != PyList_GET_ITEM(f->handlers, op)) {
            /* not the generic handler: a wait loop, a trap, a fault handler -- called */
            long n = PyLong_AsLong(PyList_GET_ITEM(ncy, pc));
            if (n == -1 && PyErr_Occurred()) goto fail;
            e = cyc + n;
            if (e > f->h) break;
            f->cyc = cyc;
            TRY(set_T(f));
            PyObject *a = PyLong_FromLongLong(pc);
            if (a == NULL) goto fail;
            PyObject *res = PyObject_CallOneArg(h, a);
            Py_DECREF(a);
            if (res == NULL) goto fail;
            npc = PyLong_AsLongLong(res);
            Py_DECREF(res);
            if (npc == -1 && PyErr_Occurred()) goto fail;
            TRY(reload_H(f));
            pc = npc; cyc = e; k++;
            continue;
        }
        int n = f->cyc_of[op];
        e = cyc + n;
        if (e > f->h) break;
        f->cyc = cyc;
        int lo = op & 0x0F, hi = op >> 4;
        /* the ALU groups: ADD ADDC ORL ANL XRL SUBB, MOV A,src (and MOV A,#data at 0x74) */
        if (lo >= 4 && (hi == 0x2 || hi == 0x3 || hi == 0x4 || hi == 0x5 || hi == 0x6 || hi == 0x9
                        || (hi == 0xE && lo >= 5)) ) {
            int len;
            if (lo == 4) { v = c[pc + 1]; len = 2; }
            else if (lo == 5) { GET(v, rd(f, c[pc + 1], 0)); len = 2; }
            else if (lo < 8) { v = r[RI(lo - 6)]; len = 1; }
            else { v = r[RN(lo - 8)]; len = 1; }
            alu(f, hi == 0xE ? 0xE : hi, v);
            npc = pc + len;
            goto next;
        }
        if (op == 0x74) { s[ACC] = c[pc + 1]; npc = pc + 2; goto next; }
        if ((op & 0x1F) == 0x01) { npc = ((pc + 2) & 0xF800) | ((op >> 5) << 8) | c[pc + 1]; goto next; }
        if ((op & 0x1F) == 0x11) {
            TRY(call(f, pc + 2));
            npc = ((pc + 2) & 0xF800) | ((op >> 5) << 8) | c[pc + 1];
            goto next;
        }
        if (hi <= 1 && lo >= 4) {                        /* INC / DEC */
            int dl = hi == 0 ? 1 : -1;
            if (lo == 4) { s[ACC] = (uint8_t)(s[ACC] + dl); npc = pc + 1; }
            else if (lo == 5) {
                d = c[pc + 1];
                GET(x, rd(f, d, 1));
                TRY(wr(f, n, d, (x + dl) & 0xFF));
                npc = pc + 2;
            } else {
                int ad = lo < 8 ? RI(lo - 6) : RN(lo - 8);
                r[ad] = (uint8_t)(r[ad] + dl);
                npc = pc + 1;
            }
            goto next;
        }
        if (hi >= 7 && lo >= 8) {                        /* the Rn column of 0x78..0xFF */
            int rn = lo - 8, ad;
            switch (hi) {
            case 0x7: r[RN(rn)] = c[pc + 1]; npc = pc + 2; break;                   /* MOV Rn,#data */
            case 0x8: TRY(wr(f, n, c[pc + 1], r[RN(rn)])); npc = pc + 2; break;      /* MOV direct,Rn */
            case 0xA: GET(v, rd(f, c[pc + 1], 0)); r[RN(rn)] = (uint8_t)v; npc = pc + 2; break;
            case 0xB:                                                                /* CJNE Rn,#,rel */
                x = r[RN(rn)]; v = c[pc + 1];
                SETC(x < v);
                npc = x != v ? REL3 : pc + 3;
                break;
            case 0xC: ad = RN(rn); v = r[ad]; r[ad] = s[ACC]; s[ACC] = (uint8_t)v; npc = pc + 1; break;
            case 0xD:                                                                /* DJNZ Rn,rel */
                ad = RN(rn); v = (r[ad] - 1) & 0xFF; r[ad] = (uint8_t)v;
                npc = v ? REL2 : pc + 2;
                break;
            case 0xF: r[RN(rn)] = s[ACC]; npc = pc + 1; break;                       /* MOV Rn,A */
            default: goto unknown;
            }
            goto next;
        }
        switch (op) {
        case 0x00: npc = pc + 1; break;
        case 0x02: npc = (c[pc + 1] << 8) | c[pc + 2]; break;
        case 0x12: TRY(call(f, pc + 3)); npc = (c[pc + 1] << 8) | c[pc + 2]; break;
        case 0x03: x = s[ACC]; s[ACC] = (uint8_t)((x >> 1) | ((x & 1) << 7)); npc = pc + 1; break;
        case 0x13: x = s[ACC]; v = s[PSW]; s[ACC] = (uint8_t)((x >> 1) | (v & 0x80));
                   s[PSW] = (uint8_t)((v & 0x7F) | ((x & 1) << 7)); npc = pc + 1; break;
        case 0x23: x = s[ACC]; s[ACC] = (uint8_t)(((x << 1) & 0xFF) | (x >> 7)); npc = pc + 1; break;
        case 0x33: x = s[ACC]; v = s[PSW]; s[ACC] = (uint8_t)(((x << 1) & 0xFF) | (v >> 7));
                   s[PSW] = (uint8_t)((v & 0x7F) | (x & 0x80)); npc = pc + 1; break;
        case 0x10:                                                                     /* JBC */
            b = c[pc + 1];
            GET(v, brd(f, b, 1));
            if (v) { TRY(bwr(f, n, b, 0)); npc = REL3; } else npc = pc + 3;
            break;
        case 0x20: GET(v, brd(f, c[pc + 1], 0)); npc = v ? REL3 : pc + 3; break;
        case 0x30: GET(v, brd(f, c[pc + 1], 0)); npc = v ? pc + 3 : REL3; break;
        case 0x22: { long long t = ret(f); if (t < 0) goto fail; npc = t; break; }
        case 0x32: {
            long long t = ret(f);
            if (t < 0) goto fail;
            TRY(set_T(f));
            PyObject *res = PyObject_CallNoArgs(f->reti);
            if (res == NULL) goto fail;
            Py_DECREF(res);
            TRY(reload_H(f));
            npc = t;
            break;
        }
        case 0x42: case 0x52: case 0x62:
            d = c[pc + 1];
            GET(x, rd(f, d, 1));
            v = hi == 4 ? (x | s[ACC]) : hi == 5 ? (x & s[ACC]) : (x ^ s[ACC]);
            TRY(wr(f, n, d, v));
            npc = pc + 2;
            break;
        case 0x43: case 0x53: case 0x63:
            d = c[pc + 1];
            GET(x, rd(f, d, 1));
            v = hi == 4 ? (x | c[pc + 2]) : hi == 5 ? (x & c[pc + 2]) : (x ^ c[pc + 2]);
            TRY(wr(f, n, d, v));
            npc = pc + 3;
            break;
        case 0x40: npc = (s[PSW] & 0x80) ? REL2 : pc + 2; break;
        case 0x50: npc = (s[PSW] & 0x80) ? pc + 2 : REL2; break;
        case 0x60: npc = s[ACC] ? pc + 2 : REL2; break;
        case 0x70: npc = s[ACC] ? REL2 : pc + 2; break;
        case 0x80: npc = REL2; break;
        case 0x72: GET(v, brd(f, c[pc + 1], 0)); if (v) s[PSW] |= 0x80; npc = pc + 2; break;
        case 0xA0: GET(v, brd(f, c[pc + 1], 0)); if (!v) s[PSW] |= 0x80; npc = pc + 2; break;
        case 0x82: GET(v, brd(f, c[pc + 1], 0)); if (!v) s[PSW] &= 0x7F; npc = pc + 2; break;
        case 0xB0: GET(v, brd(f, c[pc + 1], 0)); if (v) s[PSW] &= 0x7F; npc = pc + 2; break;
        case 0xA2: GET(v, brd(f, c[pc + 1], 0)); SETC(v); npc = pc + 2; break;
        case 0x92: TRY(bwr(f, n, c[pc + 1], s[PSW] >> 7)); npc = pc + 2; break;
        case 0xB2: b = c[pc + 1]; GET(v, brd(f, b, 1)); TRY(bwr(f, n, b, v ^ 1)); npc = pc + 2; break;
        case 0xC2: TRY(bwr(f, n, c[pc + 1], 0)); npc = pc + 2; break;
        case 0xD2: TRY(bwr(f, n, c[pc + 1], 1)); npc = pc + 2; break;
        case 0xB3: s[PSW] ^= 0x80; npc = pc + 1; break;
        case 0xC3: s[PSW] &= 0x7F; npc = pc + 1; break;
        case 0xD3: s[PSW] |= 0x80; npc = pc + 1; break;
        case 0x73: npc = (s[ACC] + ((s[DPH] << 8) | s[DPL])) & 0xFFFF; break;
        case 0x75: TRY(wr(f, n, c[pc + 1], c[pc + 2])); npc = pc + 3; break;
        case 0x76: case 0x77: r[RI(op - 0x76)] = c[pc + 1]; npc = pc + 2; break;
        case 0x86: case 0x87: TRY(wr(f, n, c[pc + 1], r[RI(op - 0x86)])); npc = pc + 2; break;
        case 0xA6: case 0xA7: GET(v, rd(f, c[pc + 1], 0)); r[RI(op - 0xA6)] = (uint8_t)v; npc = pc + 2; break;
        case 0xF6: case 0xF7: r[RI(op - 0xF6)] = s[ACC]; npc = pc + 1; break;
        case 0xC6: case 0xC7: d = RI(op - 0xC6); v = r[d]; r[d] = s[ACC]; s[ACC] = (uint8_t)v; npc = pc + 1; break;
        case 0xD6: case 0xD7:
            d = RI(op - 0xD6); x = s[ACC]; v = r[d];
            s[ACC] = (uint8_t)((x & 0xF0) | (v & 0x0F));
            r[d] = (uint8_t)((v & 0xF0) | (x & 0x0F));
            npc = pc + 1;
            break;
        case 0xB6: case 0xB7:
            x = r[RI(op - 0xB6)]; v = c[pc + 1];
            SETC(x < v);
            npc = x != v ? REL3 : pc + 3;
            break;
        case 0xE2: case 0xE3: {
            int ad = (s[P2] << 8) | RI(op - 0xE2);
            s[ACC] = ad < f->xsize ? f->x[ad] : 0xFF;
            npc = pc + 1;
            break;
        }
        case 0xF2: case 0xF3: {
            int ad = (s[P2] << 8) | RI(op - 0xF2);
            if (ad < f->xsize) f->x[ad] = s[ACC];
            npc = pc + 1;
            break;
        }
        case 0x83: s[ACC] = c[(s[ACC] + pc + 1) & 0xFFFF]; npc = pc + 1; break;
        case 0x93: s[ACC] = c[(s[ACC] + ((s[DPH] << 8) | s[DPL])) & 0xFFFF]; npc = pc + 1; break;
        case 0x84:
            x = s[ACC]; v = s[B_]; b = s[PSW] & 0x7B;
            if (v == 0) { s[PSW] = (uint8_t)(b | 0x04); npc = pc + 1; break; }
            s[ACC] = (uint8_t)(x / v); s[B_] = (uint8_t)(x % v); s[PSW] = (uint8_t)b;
            npc = pc + 1;
            break;
        case 0xA4:
            x = s[ACC] * s[B_];
            s[ACC] = (uint8_t)(x & 0xFF); s[B_] = (uint8_t)(x >> 8);
            b = s[PSW] & 0x7B;
            if (x > 0xFF) b |= 0x04;
            s[PSW] = (uint8_t)b;
            npc = pc + 1;
            break;
        case 0x85: GET(v, rd(f, c[pc + 1], 0)); TRY(wr(f, n, c[pc + 2], v)); npc = pc + 3; break;
        case 0x90: s[DPH] = c[pc + 1]; s[DPL] = c[pc + 2]; npc = pc + 3; break;
        case 0xA3:
            d = s[DPL] + 1; s[DPL] = (uint8_t)d;
            if (d > 0xFF) s[DPH] = (uint8_t)(s[DPH] + 1);
            npc = pc + 1;
            break;
        case 0xB4:
            x = s[ACC]; v = c[pc + 1];
            SETC(x < v);
            npc = x != v ? REL3 : pc + 3;
            break;
        case 0xB5:
            x = s[ACC]; GET(v, rd(f, c[pc + 1], 0));
            SETC(x < v);
            npc = x != v ? REL3 : pc + 3;
            break;
        case 0xC0: GET(v, rd(f, c[pc + 1], 0)); TRY(push(f, v)); npc = pc + 2; break;
        case 0xD0: d = c[pc + 1]; GET(v, pop(f)); TRY(wr(f, n, d, v)); npc = pc + 2; break;
        case 0xC4: x = s[ACC]; s[ACC] = (uint8_t)(((x << 4) & 0xF0) | (x >> 4)); npc = pc + 1; break;
        case 0xC5: d = c[pc + 1]; GET(v, rd(f, d, 0)); TRY(wr(f, n, d, s[ACC])); s[ACC] = (uint8_t)v; npc = pc + 2; break;
        case 0xD4:
            x = s[ACC]; b = s[PSW];
            if ((x & 0x0F) > 9 || (b & 0x40)) { x += 6; if (x > 0xFF) b |= 0x80; x &= 0xFF; }
            if ((x >> 4) > 9 || (b & 0x80)) { x += 0x60; if (x > 0xFF) b |= 0x80; x &= 0xFF; }
            s[ACC] = (uint8_t)x; s[PSW] = (uint8_t)b;
            npc = pc + 1;
            break;
        case 0xD5:
            d = c[pc + 1];
            GET(x, rd(f, d, 1));
            v = (x - 1) & 0xFF;
            TRY(wr(f, n, d, v));
            npc = v ? REL3 : pc + 3;
            break;
        case 0xE0: { int ad = (s[DPH] << 8) | s[DPL]; s[ACC] = ad < f->xsize ? f->x[ad] : 0xFF; npc = pc + 1; break; }
        case 0xF0: { int ad = (s[DPH] << 8) | s[DPL]; if (ad < f->xsize) f->x[ad] = s[ACC]; npc = pc + 1; break; }
        case 0xE4: s[ACC] = 0; npc = pc + 1; break;
        case 0xF4: s[ACC] ^= 0xFF; npc = pc + 1; break;
        case 0xF5: TRY(wr(f, n, c[pc + 1], s[ACC])); npc = pc + 2; break;
        default:
        unknown:
            PyErr_Format(PyExc_SystemError, "mcs51 fast loop: opcode 0x%02X has no case", op);
            goto fail;
        }
    next:
        pc = npc; cyc = e; k++;
    }
    f->last_pc = pc; f->last_cyc = cyc; f->last_k = k;
    return Py_BuildValue("LLL", pc, cyc, k);
fail:
    f->last_pc = pc; f->last_cyc = cyc; f->last_k = k;
    return NULL;
}

static PyObject *Fast_last(Fast *f, PyObject *unused) {
    return Py_BuildValue("LLL", f->last_pc, f->last_cyc, f->last_k);
}

static int Fast_init(Fast *f, PyObject *args, PyObject *kw) {
    static char *names[] = {"code", "ram", "sfr", "xram", "ext", "watch", "handlers", "srd", "swr",
                            "T", "H", "sphw", "reti", "fault", "top", "cycles", NULL};
    PyObject *o[14];
    int top;
    Py_buffer cy;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O!O!O!O!O!O!O!O!O!O!O!O!OOiy*", names,
            &PyByteArray_Type, &o[0], &PyByteArray_Type, &o[1], &PyByteArray_Type, &o[2],
            &PyByteArray_Type, &o[3], &PyByteArray_Type, &o[4], &PyByteArray_Type, &o[5],
            &PyList_Type, &o[6], &PyList_Type, &o[7], &PyList_Type, &o[8],
            &PyList_Type, &o[9], &PyList_Type, &o[10], &PyList_Type, &o[11], &o[12], &o[13], &top, &cy))
        return -1;
    if (cy.len != 256) {
        PyBuffer_Release(&cy);
        PyErr_SetString(PyExc_ValueError, "mcs51 fast loop: cycles is 256 bytes, one an opcode");
        return -1;
    }
    memcpy(f->cyc_of, cy.buf, 256);
    PyBuffer_Release(&cy);
    if (PyByteArray_GET_SIZE(o[1]) != 256 || PyByteArray_GET_SIZE(o[2]) != 256
        || PyByteArray_GET_SIZE(o[4]) != 4 || PyByteArray_GET_SIZE(o[5]) != 4
        || PyList_GET_SIZE(o[6]) != 256 || PyList_GET_SIZE(o[7]) != 256 || PyList_GET_SIZE(o[8]) != 256
        || PyList_GET_SIZE(o[9]) != 1 || PyList_GET_SIZE(o[10]) != 1 || PyList_GET_SIZE(o[11]) != 1
        || top < 0x08 || top > 0xFF) {
        PyErr_SetString(PyExc_ValueError, "mcs51 fast loop: memories or tables of the wrong size");
        return -1;
    }
    PyObject **slots[14] = {&f->code, &f->ram, &f->sfr, &f->xram, &f->ext, &f->watch, &f->handlers,
                            &f->srd, &f->swr, &f->T, &f->H, &f->sphw, &f->reti, &f->fault};
    for (int i = 0; i < 14; i++) {
        Py_INCREF(o[i]);
        Py_XSETREF(*slots[i], o[i]);
    }
    f->top = top;
    return 0;
}

static int Fast_traverse(Fast *f, visitproc visit, void *arg) {
    Py_VISIT(f->code); Py_VISIT(f->ram); Py_VISIT(f->sfr); Py_VISIT(f->xram); Py_VISIT(f->ext);
    Py_VISIT(f->watch); Py_VISIT(f->handlers); Py_VISIT(f->srd); Py_VISIT(f->swr); Py_VISIT(f->T);
    Py_VISIT(f->H); Py_VISIT(f->sphw); Py_VISIT(f->reti); Py_VISIT(f->fault);
    return 0;
}

static int Fast_clear(Fast *f) {
    Py_CLEAR(f->code); Py_CLEAR(f->ram); Py_CLEAR(f->sfr); Py_CLEAR(f->xram); Py_CLEAR(f->ext);
    Py_CLEAR(f->watch); Py_CLEAR(f->handlers); Py_CLEAR(f->srd); Py_CLEAR(f->swr); Py_CLEAR(f->T);
    Py_CLEAR(f->H); Py_CLEAR(f->sphw); Py_CLEAR(f->reti); Py_CLEAR(f->fault);
    return 0;
}

static void Fast_dealloc(Fast *f) {
    PyObject_GC_UnTrack(f);
    Fast_clear(f);
    Py_TYPE(f)->tp_free((PyObject *)f);
}

static PyMethodDef Fast_methods[] = {
    {"run", (PyCFunction)Fast_run, METH_VARARGS,
     "run(prog, ncy, pc, cycle, port_callback) -> (pc, cycle, instructions): the fast loop"},
    {"last", (PyCFunction)Fast_last, METH_NOARGS,
     "(pc, cycle, instructions) where the last run stopped, also when it raised"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject FastType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "emulator.hw.mcs51._fast.FastLoop",
    .tp_basicsize = sizeof(Fast),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "The MCS-51 core's fast loop over the core's memories (see core.py)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Fast_init,
    .tp_dealloc = (destructor)Fast_dealloc,
    .tp_traverse = (traverseproc)Fast_traverse,
    .tp_clear = (inquiry)Fast_clear,
    .tp_methods = Fast_methods,
};

static PyMethodDef module_methods[] = {
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {
    PyModuleDef_HEAD_INIT, "emulator.hw.mcs51._fast",
    "The MCS-51 core's fast loop, compiled (core.py is the reference).", -1, module_methods,
};

PyMODINIT_FUNC PyInit__fast(void) {
    if (PyType_Ready(&FastType) < 0) return NULL;
    PyObject *m = PyModule_Create(&moddef);
    if (m == NULL) return NULL;
    Py_INCREF(&FastType);
    if (PyModule_AddObject(m, "FastLoop", (PyObject *)&FastType) < 0) {
        Py_DECREF(&FastType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
