/*
 * play.c: open a package, play N frames, print one checksum line per frame.
 *
 *   cc -std=c11 -I ffi/include ffi/examples/play.c target/debug/libcloudloop.a \
 *      -lpthread -ldl -lm -o play
 *   ./play PACKAGE FRAMES [SEED] [--f32]
 *
 * Each line: the frame's index, sources a and b (-1: not blended), weight w, and the FNV-1a
 * 64-bit hash of its quantized density and attenuation planes (cl_player_next), or with --f32
 * the sums of the dequantized planes (cl_player_next_f32); for packages with a skylight
 * channel also the sky visibility plane's (cl_player_channel / cl_player_channel_f32, ABI 2).
 * Exit 1 with cl_last_error() on failure. ffi/tests/c_example.rs builds and runs it, also under AddressSanitizer.
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cloudloop.h"

static uint64_t fnv1a(uint64_t h, const void *data, size_t len) {
    const unsigned char *p = data;
    for (size_t i = 0; i < len; i++) {
        h ^= p[i];
        h *= 0x100000001b3ULL;
    }
    return h;
}

static double sum(const float *v, size_t n) {
    double s = 0.0;
    for (size_t i = 0; i < n; i++) s += v[i];
    return s;
}

static int fail(const char *what) {
    fprintf(stderr, "play: %s: %s\n", what, cl_last_error());
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: %s PACKAGE FRAMES [SEED] [--f32]\n", argv[0]);
        return 2;
    }
    unsigned long long frames = strtoull(argv[2], NULL, 10);
    uint64_t seed = argc > 3 ? strtoull(argv[3], NULL, 10) : 0;
    int use_f32 = argc > 4 && strcmp(argv[4], "--f32") == 0;

    cl_package *pkg = NULL;
    if (cl_package_open(argv[1], &pkg) != CL_OK) return fail("cannot open");
    cl_package_info info;
    info.struct_size = sizeof info;
    if (cl_package_get_info(pkg, &info) != CL_OK) {
        cl_package_close(pkg);
        return fail("cannot describe");
    }
    printf("package frames %" PRIu32 " dims %" PRIu32 " %" PRIu32 " %" PRIu32 " bits %" PRIu32
           " interval %" PRIu32 "\n",
           cl_package_frames(pkg), info.dims[0], info.dims[1], info.dims[2], info.density_bits,
           info.interval);

    cl_player_options opts;
    cl_player_options_default(&opts);
    opts.seed = seed;
    cl_player *player = NULL;
    int rc = cl_player_new_with(pkg, &opts, &player);
    cl_package_close(pkg); /* the player keeps the package alive */
    if (rc != CL_OK) return fail("cannot play");

    size_t voxels = (size_t)info.dims[0] * info.dims[1] * info.dims[2];
    float *density = NULL, *attenuation = NULL, *sky = NULL;
    if (use_f32) {
        density = malloc(voxels * sizeof *density);
        attenuation = malloc(voxels * sizeof *attenuation);
        sky = malloc(voxels * sizeof *sky);
        if (!density || !attenuation || !sky) {
            fprintf(stderr, "play: out of memory\n");
            free(density);
            free(attenuation);
            free(sky);
            cl_player_free(player);
            return 1;
        }
    }
    int status = 0;
    for (unsigned long long l = 0; l < frames; l++) {
        if (use_f32) {
            if (cl_player_next_f32(player, density, attenuation, voxels) != CL_OK) {
                status = fail("frame");
                break;
            }
            printf("frame %llu density_sum %.9e attenuation_sum %.9e", l, sum(density, voxels),
                   sum(attenuation, voxels));
            /* Packages baked with --skylight N: the sky visibility plane (ABI 2). */
            if (cl_player_channel_f32(player, CL_CHANNEL_SKYLIGHT, sky, voxels) == CL_OK)
                printf(" skylight_sum %.9e", sum(sky, voxels));
            printf("\n");
        } else {
            cl_frame f;
            if (cl_player_next(player, &f) != CL_OK) {
                status = fail("frame");
                break;
            }
            size_t bytes = voxels * (f.bits / 8);
            uint64_t basis = 0xcbf29ce484222325ULL;
            printf("frame %" PRIu64 " a %" PRIu32 " b %" PRId32 " w %.6f density %016" PRIx64
                   " attenuation %016" PRIx64,
                   f.index, f.a, f.b, (double)f.w, fnv1a(basis, f.density, bytes),
                   fnv1a(basis, f.attenuation, bytes));
            cl_plane s;
            if (cl_player_channel(player, CL_CHANNEL_SKYLIGHT, &s) == CL_OK)
                printf(" skylight %016" PRIx64, fnv1a(basis, s.data, voxels * (s.bits / 8)));
            printf("\n");
        }
    }
    free(density);
    free(attenuation);
    free(sky);
    cl_player_free(player);
    return status;
}
