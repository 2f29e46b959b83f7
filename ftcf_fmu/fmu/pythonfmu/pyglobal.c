/* Linked into the FMU's Linux binary by `build_fmus.py --link-libpython`.
 *
 * pythonfmu's binary does not link libpython, so a host that is not a Python process
 * cannot resolve its Python symbols. The build adds libpython and this library as
 * DT_NEEDED entries of the binary: libpython satisfies the binary's own symbols, and
 * this constructor makes libpython's symbols global, which the C extensions that the
 * interpreter loads later (numpy) need. In a Python process of the same version the
 * library is already loaded and this is a no-op.
 */
#include <dlfcn.h>
#include <stdio.h>
#ifndef LIBPYTHON
#error LIBPYTHON must name the libpython to promote
#endif
__attribute__((constructor)) static void ftcf_promote_libpython(void) {
    if (!dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD) &&
        !dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL))
        fprintf(stderr, "ftcf-fmu: cannot load %s: %s\n", LIBPYTHON, dlerror());
}
