// Loads the built Godot 4 GDExtension (godot_sample/godot4/bin/libstdgen_godot4.so) the way Godot does
// (dlopen, then the entry symbol named in stdgen.gdextension) with a stand-in get_proc_address, and checks
// what can be checked without Godot:
//   - the entry symbol exists and the library's dependencies (libstdgen.so via rpath $ORIGIN) resolve;
//   - every interface function it asks for is one that Godot 4.3's gdextension_interface.h documents
//     (`@name <function>`), so a misspelt name cannot slip through to a Godot run;
//   - it asks for the initialisation level SCENE and sets both callbacks;
//   - when Godot lacks one of those functions, init refuses (returns false) instead of going on.
// Nothing is initialised: the stand-in functions are never called. Running the node needs Godot 4.
// Usage: godot4_load_test LIB.so gdextension_interface.h
#include "gdextension_interface.h"

#include <dlfcn.h>

#include <cstdio>
#include <fstream>
#include <set>
#include <string>
#include <vector>

namespace {

std::vector<std::string> g_asked;
std::string g_refuse; // a name to answer with NULL

void stand_in() {}

GDExtensionInterfaceFunctionPtr get_proc(const char *name) {
    g_asked.emplace_back(name);
    if (g_refuse == name) return nullptr;
    return stand_in;
}

} // namespace

int main(int argc, char **argv) {
    if (argc != 3) {
        std::fprintf(stderr, "usage: godot4_load_test LIB.so gdextension_interface.h\n");
        return 2;
    }
    std::set<std::string> documented;
    {
        std::ifstream h(argv[2]);
        if (!h) {
            std::fprintf(stderr, "godot4_load_test: cannot read %s\n", argv[2]);
            return 2;
        }
        std::string line;
        const std::string tag = " * @name ";
        while (std::getline(h, line))
            if (line.compare(0, tag.size(), tag) == 0) documented.insert(line.substr(tag.size()));
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == nullptr) {
        std::fprintf(stderr, "STDGEN_GODOT4_LOAD_TEST: FAIL dlopen: %s\n", dlerror());
        return 1;
    }
    auto init = reinterpret_cast<GDExtensionInitializationFunction>(dlsym(lib, "stdgen_godot4_init"));
    if (init == nullptr) {
        std::fprintf(stderr, "STDGEN_GODOT4_LOAD_TEST: FAIL no entry symbol stdgen_godot4_init\n");
        return 1;
    }
    int failures = 0;
    GDExtensionInitialization ini{};
    const GDExtensionBool ok = init(get_proc, nullptr, &ini);
    if (!ok) {
        std::fprintf(stderr, "FAIL: init returned false with every function present\n");
        ++failures;
    }
    if (ini.minimum_initialization_level != GDEXTENSION_INITIALIZATION_SCENE || ini.initialize == nullptr ||
        ini.deinitialize == nullptr) {
        std::fprintf(stderr, "FAIL: init set level %d, initialize %p, deinitialize %p\n",
                     static_cast<int>(ini.minimum_initialization_level), reinterpret_cast<void *>(ini.initialize),
                     reinterpret_cast<void *>(ini.deinitialize));
        ++failures;
    }
    const std::vector<std::string> asked = g_asked;
    for (const auto &name : asked) {
        if (documented.count(name) == 0) {
            std::fprintf(stderr, "FAIL: the extension asks for '%s', which %s does not document\n", name.c_str(),
                         argv[2]);
            ++failures;
        }
    }
    std::printf("the extension asks for %zu interface functions, all documented in %zu @name entries\n", asked.size(),
                documented.size());
    // Each function missing in turn: init must refuse.
    for (const auto &name : asked) {
        g_refuse = name;
        g_asked.clear();
        GDExtensionInitialization again{};
        if (init(get_proc, nullptr, &again)) {
            std::fprintf(stderr, "FAIL: init went on without '%s'\n", name.c_str());
            ++failures;
        }
    }
    if (asked.size() < 10) {
        std::fprintf(stderr, "FAIL: only %zu functions asked for\n", asked.size());
        ++failures;
    }
    dlclose(lib);
    if (failures != 0) {
        std::printf("STDGEN_GODOT4_LOAD_TEST: FAIL (%d)\n", failures);
        return 1;
    }
    std::printf("STDGEN_GODOT4_LOAD_TEST: PASS\n");
    return 0;
}
