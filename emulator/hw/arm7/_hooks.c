/* The ARM7 core's per-block and per-instruction cycle hooks in C (emulator/hw/arm7/core.py).
 *
 * core.py stays the reference: Arm7Core._on_block_raw and Arm7Core._on_fix are the same
 * hooks in Python, used with INSFIL_PURE=1, where this module is not built, in the
 * per-instruction reference mode, and by these C hooks themselves for every case but the
 * common one. Unicorn calls them with the GIL released (its library is a ctypes CDLL), so
 * they touch no Python object: only the state block below, which core.py allocates with
 * ctypes and reads through properties (cycles, instructions, budget, ...).
 *
 * The block hook does what _on_block_raw does for a block whose cost is in the table (an
 * open-addressed copy of core.py's ``_blocks`` cost entries, filled by core.py as it
 * analyses blocks): the pending fall-through correction, the budget stop, the block's cost
 * and count, the next fall-through. Anything else (a block not analysed yet, a count-limited
 * partial run, a precise stop inside the block) it hands, untouched, to the Python hook.
 * The fix hook is _on_fix: a conditional instruction whose failure changes the cost, and
 * the multiplier's early termination on Rs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

typedef void (*hook_fn)(void *uc, uint64_t address, uint32_t size, void *user_data);

typedef struct {
    int64_t cycles, instructions, budget;
    int64_t pending_fall, pending_delta;
    int64_t suffix_key;                 /* the running block's key, or -1 (core.py's own dict) */
    int64_t partial, precise_stops;
    int64_t mask;                       /* table slots - 1 */
    int64_t *keys;                      /* -1: empty */
    int64_t *vals;                      /* cost, count, fall-through, delta per slot */
    void *uch;
    int (*emu_stop)(void *uch);
    int (*reg_read)(void *uch, int regid, void *value);
    hook_fn fallback;                   /* core.py's _on_block_raw (a ctypes callback) */
    int64_t cpsr_id;
    uint8_t cond_pass[256];             /* [cond * 16 + (CPSR >> 28)] */
    int64_t hits, misses;
} State;

typedef struct {
    State *st;
    int64_t cond, fail, reg, is_signed;
} Fix;

static inline int64_t slot_of(int64_t key, int64_t mask) {
    /* core.py computes the same (Arm7Core._table_put) */
    uint64_t k = (uint64_t)key;
    return (int64_t)((k ^ (k >> 32) ^ (k >> 17)) & (uint64_t)mask);
}

static void block_hook(void *uc, uint64_t address, uint32_t size, void *ud) {
    State *s = (State *)ud;
    if (s->partial) goto fallback;
    int64_t c = s->cycles;
    if (s->pending_fall >= 0 && (int64_t)address == s->pending_fall) c += s->pending_delta;
    if (c >= s->budget) {
        s->pending_fall = -1;
        s->cycles = c;
        s->emu_stop(s->uch);
        return;
    }
    int64_t key = ((int64_t)size << 32) | (int64_t)address;
    int64_t i = slot_of(key, s->mask);
    while (s->keys[i] != key) {
        if (s->keys[i] == -1) goto fallback;
        i = (i + 1) & s->mask;
    }
    const int64_t *v = s->vals + 4 * i;
    if (c + v[0] > s->budget && s->precise_stops && v[1] > 1) goto fallback;
    s->cycles = c + v[0];
    s->instructions += v[1];
    if (v[2] >= 0) {
        s->pending_fall = v[2];
        s->pending_delta = v[3];
    } else {
        s->pending_fall = -1;
    }
    s->suffix_key = key;
    s->hits++;
    return;
fallback:
    s->misses++;
    s->fallback(uc, address, size, NULL);
}

static int multiplier_m(uint32_t v, int is_signed) {
    if (is_signed && (v & 0x80000000u)) v ^= 0xFFFFFFFFu;
    return v < 0x100u ? 1 : v < 0x10000u ? 2 : v < 0x1000000u ? 3 : 4;
}

static void fix_hook(void *uc, uint64_t address, uint32_t size, void *ud) {
    Fix *f = (Fix *)ud;
    State *s = f->st;
    uint32_t v = 0;
    if (f->cond != 14) {                                   /* not AL */
        s->reg_read(s->uch, (int)s->cpsr_id, &v);
        if (!s->cond_pass[f->cond * 16 + (v >> 28)]) {
            s->cycles += f->fail;
            return;
        }
    }
    if (f->reg >= 0) {
        s->reg_read(s->uch, (int)f->reg, &v);
        s->cycles += multiplier_m(v, (int)f->is_signed);
    }
}

static PyObject *addresses(PyObject *m, PyObject *unused) {
    return Py_BuildValue("KKn", (unsigned long long)(uintptr_t)&block_hook,
                         (unsigned long long)(uintptr_t)&fix_hook, (Py_ssize_t)sizeof(State));
}

static PyMethodDef methods[] = {
    {"addresses", addresses, METH_NOARGS,
     "(block hook, fix hook, sizeof(State)): the C hooks' addresses for uc_hook_add"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {
    PyModuleDef_HEAD_INIT, "emulator.hw.arm7._hooks",
    "The ARM7 core's cycle hooks, compiled (core.py is the reference).", -1, methods,
};

PyMODINIT_FUNC PyInit__hooks(void) { return PyModule_Create(&moddef); }
