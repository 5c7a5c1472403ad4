/*
 * bench.c: per-frame cost of cl_player_next and cl_player_next_f32, for `make bench`
 * (bench/src/stages/embed.rs builds it against libcloudloop.a and compares with the Rust player).
 *
 *   ./bench PACKAGE SEED WARMUP FRAMES REPS
 *
 * Each rep makes a new player (default options, SEED), plays WARMUP frames, then times FRAMES
 * frames; prints the best rep's seconds per frame: "next S next_f32 S".
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c11 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "cloudloop.h"

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static volatile unsigned sink;

static int play(cl_package *pkg, uint64_t seed, long warm, long frames, int f32, float *d,
                float *a, size_t voxels, double *per_frame) {
    cl_player *p = NULL;
    if (cl_player_new(pkg, seed, &p) != CL_OK) return 1;
    double t0 = 0.0;
    for (long l = 0; l < warm + frames; l++) {
        if (l == warm) t0 = now();
        if (f32) {
            if (cl_player_next_f32(p, d, a, voxels) != CL_OK) goto fail;
            sink += (unsigned)d[0] + (unsigned)a[voxels - 1];
        } else {
            cl_frame f;
            if (cl_player_next(p, &f) != CL_OK) goto fail;
            sink += ((const unsigned char *)f.density)[0] + ((const unsigned char *)f.attenuation)[0];
        }
    }
    *per_frame = (now() - t0) / (double)frames;
    cl_player_free(p);
    return 0;
fail:
    cl_player_free(p);
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 6) {
        fprintf(stderr, "usage: %s PACKAGE SEED WARMUP FRAMES REPS\n", argv[0]);
        return 2;
    }
    uint64_t seed = strtoull(argv[2], NULL, 10);
    long warm = atol(argv[3]), frames = atol(argv[4]);
    int reps = atoi(argv[5]);
    cl_package *pkg = NULL;
    if (frames < 1 || reps < 1 || cl_package_open(argv[1], &pkg) != CL_OK) {
        fprintf(stderr, "bench: %s\n", frames < 1 || reps < 1 ? "bad arguments" : cl_last_error());
        return 1;
    }
    uint32_t dims[3];
    cl_package_dims(pkg, dims);
    size_t voxels = (size_t)dims[0] * dims[1] * dims[2];
    float *d = malloc(voxels * sizeof *d), *a = malloc(voxels * sizeof *a);
    double best[2] = {1e30, 1e30};
    int rc = d && a ? 0 : 1;
    for (int r = 0; r < reps && rc == 0; r++) {
        for (int mode = 0; mode < 2 && rc == 0; mode++) {
            double s = 0.0;
            rc = play(pkg, seed, warm, frames, mode, d, a, voxels, &s);
            if (rc == 0 && s < best[mode]) best[mode] = s;
        }
    }
    if (rc != 0)
        fprintf(stderr, "bench: %s\n", cl_last_error());
    else
        printf("next %.9e next_f32 %.9e\n", best[0], best[1]);
    free(d);
    free(a);
    cl_package_close(pkg);
    return rc;
}
