/* See auv_arena.h. */
#include "auv_arena.h"

#include <string.h>

static _Thread_local auv_arena *current;

void auv_arena_use(auv_arena *arena) {
    current = arena;
    if (arena) arena->used = 0;
}

void *auv_arena_malloc(size_t n) {
    auv_arena *a = current;
    size_t need = (n + 15) & ~(size_t)15;
    if (!a || a->used + need > a->size) {
        if (a) a->fallbacks++;
        return malloc(n);
    }
    void *p = a->base + a->used;
    a->used += need;
    if (a->used > a->high_water) a->high_water = a->used;
    return p;
}

void *auv_arena_calloc(size_t count, size_t n) {
    void *p = auv_arena_malloc(count * n);
    if (p) memset(p, 0, count * n);
    return p;
}

void auv_arena_free(void *p) {
    auv_arena *a = current;
    unsigned char *q = (unsigned char *)p;
    if (a && q >= a->base && q < a->base + a->size) return;
    free(p);
}
