/* DAQP's allocations from a buffer the filter owns: compiled into DAQP's sources with
 * `-include auv_arena.h`, so that a filter step allocates nothing (the buffer is taken by
 * auv_filter_create). Each QP solve starts the buffer afresh; free() of a pointer inside it
 * does nothing. A request the buffer cannot hold goes to the C library's malloc and is
 * counted (auv_filter_output.alloc_fallbacks), which the replay program checks is zero. */
#ifndef AUV_ARENA_H
#define AUV_ARENA_H
#include <stddef.h>
#include <stdlib.h>

typedef struct {
    unsigned char *base;
    size_t size, used, high_water;
    long fallbacks;
} auv_arena;

void auv_arena_use(auv_arena *arena);   /* the arena of the calling thread's next solve */
void *auv_arena_malloc(size_t n);
void *auv_arena_calloc(size_t count, size_t n);
void auv_arena_free(void *p);

#ifdef AUV_ARENA_REDIRECT
#define malloc(n) auv_arena_malloc(n)
#define calloc(k, n) auv_arena_calloc(k, n)
#define free(p) auv_arena_free(p)
#endif
#endif
