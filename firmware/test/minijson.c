/* A small recursive-descent JSON reader (see minijson.h); the vectors are trusted, small files. */
#include "minijson.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const char *p;
    int ok;
} parser;

static void skip_ws(parser *ps)
{
    while (*ps->p == ' ' || *ps->p == '\n' || *ps->p == '\r' || *ps->p == '\t')
        ps->p++;
}

static json *node(json_kind kind)
{
    json *j = calloc(1, sizeof *j);
    if (!j) {
        fprintf(stderr, "minijson: out of memory\n");
        exit(2);
    }
    j->kind = kind;
    return j;
}

static char *parse_string(parser *ps)
{
    const char *start = ++ps->p; /* after the opening quote */
    while (*ps->p && *ps->p != '"') {
        if (*ps->p == '\\')
            ps->p++; /* the vectors hold hex and names only; an escape is kept as written */
        ps->p++;
    }
    if (*ps->p != '"') {
        ps->ok = 0;
        return NULL;
    }
    size_t n = (size_t)(ps->p - start);
    char *s = malloc(n + 1);
    memcpy(s, start, n);
    s[n] = 0;
    ps->p++;
    return s;
}

static json *parse_value(parser *ps);

static json *parse_list(parser *ps, json_kind kind, char close)
{
    json *j = node(kind), **tail = &j->child;
    ps->p++;
    skip_ws(ps);
    if (*ps->p == close) {
        ps->p++;
        return j;
    }
    while (ps->ok) {
        char *key = NULL;
        skip_ws(ps);
        if (kind == JSON_OBJECT) {
            if (*ps->p != '"') {
                ps->ok = 0;
                break;
            }
            key = parse_string(ps);
            skip_ws(ps);
            if (*ps->p++ != ':') {
                ps->ok = 0;
                break;
            }
        }
        json *v = parse_value(ps);
        if (!v)
            break;
        v->key = key;
        *tail = v;
        tail = &v->next;
        skip_ws(ps);
        if (*ps->p == ',') {
            ps->p++;
            continue;
        }
        if (*ps->p == close) {
            ps->p++;
            return j;
        }
        ps->ok = 0;
    }
    return j;
}

static json *parse_value(parser *ps)
{
    skip_ws(ps);
    char c = *ps->p;
    json *j;
    if (c == '{')
        return parse_list(ps, JSON_OBJECT, '}');
    if (c == '[')
        return parse_list(ps, JSON_ARRAY, ']');
    if (c == '"') {
        j = node(JSON_STRING);
        j->string = parse_string(ps);
        return j;
    }
    if (!strncmp(ps->p, "true", 4) || !strncmp(ps->p, "false", 5)) {
        j = node(JSON_BOOL);
        j->number = c == 't';
        ps->p += c == 't' ? 4 : 5;
        return j;
    }
    if (!strncmp(ps->p, "null", 4)) {
        ps->p += 4;
        return node(JSON_NULL);
    }
    char *end;
    double v = strtod(ps->p, &end);
    if (end == ps->p) {
        ps->ok = 0;
        return NULL;
    }
    ps->p = end;
    j = node(JSON_NUMBER);
    j->number = v;
    return j;
}

json *json_load(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "minijson: cannot open %s\n", path);
        return NULL;
    }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *text = malloc((size_t)n + 1);
    size_t got = fread(text, 1, (size_t)n, f);
    fclose(f);
    text[got] = 0;
    parser ps = {text, 1};
    json *root = parse_value(&ps);
    if (!ps.ok || !root) {
        fprintf(stderr, "minijson: %s is not valid JSON near byte %ld\n", path, (long)(ps.p - text));
        return NULL;
    }
    return root;
}

const json *json_get(const json *obj, const char *key)
{
    for (const json *m = obj ? obj->child : NULL; m; m = m->next)
        if (m->key && !strcmp(m->key, key))
            return m;
    return NULL;
}

size_t json_len(const json *arr)
{
    size_t n = 0;
    for (const json *e = arr ? arr->child : NULL; e; e = e->next)
        n++;
    return n;
}
